// Image comparison of the dcm-bench HTML report (inlined into the page by bench/show/report.py).
// Each .viewer shows one sampler's approximation at one checkpoint against the reference:
// wipe (slider) or flip (button / F key), zoom (wheel) and pan (drag), plus that run's sample pattern and
// error map. The page reads location.hash, e.g. #scene=office&sampler=dcm&cp=6&mode=flip, and records what it
// shows in data-shown-* attributes of the viewer and in one console line, so a headless browser can check it.
(function () {
  'use strict';
  const DATA = JSON.parse(document.getElementById('report-data').textContent);
  const cache = new Map();
  let active = null;

  function fnv1a(text) {
    let h = 0x811c9dc5;
    for (let i = 0; i < text.length; i++) {
      h ^= text.charCodeAt(i);
      h = Math.imul(h, 0x01000193) >>> 0;
    }
    return h.toString(16).padStart(8, '0');
  }

  function image(src) {
    let im = cache.get(src);
    if (!im) {
      im = new Image();
      im.src = src;
      cache.set(src, im);
    }
    return im.decode().then(() => im);
  }

  function Viewer(root, scene) {
    this.root = root;
    this.scene = scene;
    this.canvas = root.querySelector('.v-canvas');
    this.ctx = this.canvas.getContext('2d');
    this.sel = root.querySelector('.v-sampler');
    this.cpSel = root.querySelector('.v-cp');
    this.wipeInput = root.querySelector('.v-wipe');
    this.flipButton = root.querySelector('.v-flip');
    this.modeInputs = root.querySelectorAll('.v-mode');
    this.maskCanvas = root.querySelector('.v-mask');
    this.errCanvas = root.querySelector('.v-err');
    this.status = root.querySelector('.v-status');
    this.errCaption = root.querySelector('.v-err-caption');
    this.maskCaption = root.querySelector('.v-mask-caption');
    this.state = { sampler: scene.default.sampler, cp: scene.default.cp, mode: 'wipe', flipped: false, wipe: 0.5 };
    this.base = scene.display_scale;
    this.view = { s: this.base, tx: 0, ty: 0 };
    this.images = { ref: null, out: null, mask: null, err: null };
    this.token = 0;
    this.bind();
  }

  Viewer.prototype.bind = function () {
    const self = this;
    this.sel.addEventListener('change', () => { self.sel.blur(); self.set({ sampler: self.sel.value }); });
    this.cpSel.addEventListener('change', () => { self.cpSel.blur(); self.set({ cp: self.cpSel.value }); });
    this.wipeInput.addEventListener('input', () => { self.state.wipe = Number(self.wipeInput.value) / 1000; self.draw(); });
    this.flipButton.addEventListener('click', () => self.toggleFlip());
    this.modeInputs.forEach((el) => el.addEventListener('change', () => { if (el.checked) self.set({ mode: el.value }); }));
    this.root.querySelector('.v-reset').addEventListener('click', () => self.resetView());
    const c = this.canvas;
    c.addEventListener('wheel', (ev) => {
      ev.preventDefault();
      const r = c.getBoundingClientRect();
      self.zoomAt(ev.clientX - r.left, ev.clientY - r.top, ev.deltaY < 0 ? 1.25 : 0.8);
    }, { passive: false });
    let drag = null;
    c.addEventListener('mousedown', (ev) => {
      drag = { x: ev.clientX, y: ev.clientY, tx: self.view.tx, ty: self.view.ty };
      c.classList.add('dragging');
      active = self;
    });
    window.addEventListener('mousemove', (ev) => {
      if (!drag) return;
      self.view.tx = drag.tx + ev.clientX - drag.x;
      self.view.ty = drag.ty + ev.clientY - drag.y;
      self.draw();
    });
    window.addEventListener('mouseup', () => { drag = null; c.classList.remove('dragging'); });
    c.addEventListener('dblclick', () => self.resetView());
    this.root.addEventListener('mouseenter', () => { active = self; });
  };

  Viewer.prototype.zoomAt = function (mx, my, factor) {
    const s = Math.min(Math.max(this.view.s * factor, this.base), this.base * 64);
    const f = s / this.view.s;
    this.view.tx = mx - (mx - this.view.tx) * f;
    this.view.ty = my - (my - this.view.ty) * f;
    this.view.s = s;
    this.draw();
  };

  Viewer.prototype.resetView = function () {
    this.view = { s: this.base, tx: 0, ty: 0 };
    this.draw();
  };

  Viewer.prototype.toggleFlip = function () {
    this.set({ mode: 'flip', flipped: !this.state.flipped });
  };

  Viewer.prototype.item = function () {
    const bySampler = this.scene.items[this.state.sampler] || {};
    return bySampler[this.state.cp] || null;
  };

  Viewer.prototype.set = function (change) {
    const next = Object.assign({}, this.state, change);
    if (!(next.sampler in this.scene.items)) next.sampler = this.state.sampler;
    if (!(next.cp in this.scene.items[next.sampler])) {
      // Keep the checkpoint when the sampler changes, else fall back to its first one.
      next.cp = (this.state.cp in this.scene.items[next.sampler]) ? this.state.cp
        : Object.keys(this.scene.items[next.sampler])[0];
    }
    if (next.mode !== 'wipe' && next.mode !== 'flip') next.mode = this.state.mode;
    this.state = next;
    return this.load();
  };

  Viewer.prototype.load = function () {
    const it = this.item();
    if (!it) return Promise.resolve();
    const token = ++this.token;
    const self = this;
    this.sel.value = this.state.sampler;
    this.cpSel.value = this.state.cp;
    this.modeInputs.forEach((el) => { el.checked = el.value === self.state.mode; });
    this.wipeInput.disabled = this.state.mode !== 'wipe';
    this.maskCaption.textContent = 'Sample pattern: ' + it.n_evaluated + ' work-image pixels evaluated (black), ' +
      it.evaluated_pct.toFixed(2) + '%.';
    this.errCaption.textContent = 'Absolute error |F - A|, magma, black = 0, white = ' + it.err_max.toPrecision(3) +
      ' (display exposure; same scale for every sampler at this checkpoint).';
    return Promise.all([image(this.scene.reference), image(it.out), image(it.mask), image(it.err)]).then((ims) => {
      if (token !== self.token) return;
      [self.images.ref, self.images.out, self.images.mask, self.images.err] = ims;
      self.draw();
      self.report(it);
    });
  };

  Viewer.prototype.draw = function () {
    const ctx = this.ctx;
    const c = this.canvas;
    const ref = this.images.ref;
    const out = this.images.out;
    if (!ref || !out) return;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = '#222';
    ctx.fillRect(0, 0, c.width, c.height);
    ctx.imageSmoothingEnabled = false;
    const v = this.view;
    const paint = (im) => {
      ctx.setTransform(v.s, 0, 0, v.s, v.tx, v.ty);
      ctx.drawImage(im, 0, 0);
      ctx.setTransform(1, 0, 0, 1, 0, 0);
    };
    let label;
    if (this.state.mode === 'wipe') {
      const x = Math.round(this.state.wipe * c.width);
      paint(out);
      ctx.save();
      ctx.beginPath();
      ctx.rect(x, 0, c.width - x, c.height);
      ctx.clip();
      paint(ref);
      ctx.restore();
      ctx.fillStyle = '#00e5ff';
      ctx.fillRect(x - 1, 0, 2, c.height);
      label = this.state.sampler + '  |  reference';
    } else {
      paint(this.state.flipped ? ref : out);
      label = this.state.flipped ? 'reference' : this.state.sampler;
    }
    ctx.font = '13px sans-serif';
    const w = ctx.measureText(label).width;
    ctx.fillStyle = 'rgba(0,0,0,0.6)';
    ctx.fillRect(6, 6, w + 12, 20);
    ctx.fillStyle = '#fff';
    ctx.fillText(label, 12, 21);
    this.drawSide(this.maskCanvas, this.images.mask, '#fff');
    this.drawSide(this.errCanvas, this.images.err, '#000');
  };

  // The sample pattern (work-image resolution) and the error map follow the main view's zoom and pan.
  Viewer.prototype.drawSide = function (canvas, im, background) {
    if (!im) return;
    const ctx = canvas.getContext('2d');
    const k = canvas.width / this.canvas.width;
    const s = this.view.s * k * this.images.out.naturalWidth / im.naturalWidth;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = background;
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    // Shrinking a sparse mask without smoothing would drop samples; enlarging it keeps pixels sharp.
    ctx.imageSmoothingEnabled = s < 1;
    ctx.imageSmoothingQuality = 'high';
    ctx.setTransform(s, 0, 0, s, this.view.tx * k, this.view.ty * k);
    ctx.drawImage(im, 0, 0);
    ctx.setTransform(1, 0, 0, 1, 0, 0);
  };

  Viewer.prototype.report = function (it) {
    const s = this.state;
    const shown = s.mode === 'flip' && s.flipped ? this.scene.reference : it.out;
    const hash = fnv1a(shown);
    this.status.textContent = s.sampler + ' at ' + s.cp + '% (' + it.evaluated_pct.toFixed(2) + '% evaluated, seed ' +
      it.seed + '), relative L1 ' + (it.rel_l1 === null ? 'n/a' : it.rel_l1.toPrecision(4)) +
      (s.mode === 'flip' ? (s.flipped ? ' - showing the reference' : ' - showing the approximation')
        : ' - left: approximation, right: reference');
    const r = this.root.dataset;
    r.shownSampler = s.sampler;
    r.shownCp = s.cp;
    r.shownMode = s.mode;
    r.shownFlipped = String(s.flipped);
    r.shownSrcHash = hash;
    r.shownMaskHash = fnv1a(it.mask);
    r.shownErrHash = fnv1a(it.err);
    console.log('dcm-report shown scene=' + this.scene.name + ' sampler=' + s.sampler + ' cp=' + s.cp +
      ' mode=' + s.mode + ' flipped=' + s.flipped + ' src=' + hash);
  };

  function fromHash(viewers) {
    const q = new URLSearchParams(location.hash.replace(/^#/, ''));
    if (![...q.keys()].length) return Promise.all(viewers.map((v) => v.load()));
    const name = q.get('scene');
    const target = viewers.find((v) => v.scene.name === name) || viewers[0];
    const change = {};
    if (q.has('sampler')) change.sampler = q.get('sampler');
    if (q.has('cp')) change.cp = q.get('cp');
    if (q.has('mode')) change.mode = q.get('mode');
    if (q.has('flip')) change.flipped = q.get('flip') === '1';
    active = target;
    return Promise.all(viewers.map((v) => (v === target ? v.set(change) : v.load())));
  }

  function plotAxes() {
    document.querySelectorAll('.x-axis').forEach((sel) => {
      sel.addEventListener('change', () => {
        const box = document.getElementById(sel.dataset.target);
        box.querySelectorAll('.plots').forEach((p) => { p.hidden = p.dataset.x !== sel.value; });
      });
    });
  }

  function leaderboardCheckpoints() {
    document.querySelectorAll('.lb-cp').forEach((sel) => {
      sel.addEventListener('change', () => {
        const box = document.getElementById(sel.dataset.target);
        box.querySelectorAll('.lb').forEach((b) => { b.hidden = b.dataset.cp !== sel.value; });
      });
    });
  }

  const viewers = DATA.scenes.map((scene) => new Viewer(document.getElementById(scene.viewer_id), scene));
  active = viewers[0] || null;
  document.addEventListener('keydown', (ev) => {
    if (!active || ev.target.tagName === 'INPUT' || ev.target.tagName === 'SELECT') return;
    if (ev.key === 'f' || ev.key === 'F') active.toggleFlip();
  });
  window.addEventListener('hashchange', () => fromHash(viewers));
  plotAxes();
  leaderboardCheckpoints();
  window.dcmReportReady = fromHash(viewers).then(() => { document.body.dataset.ready = '1'; });
})();
