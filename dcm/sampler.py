"""``dcm``: Guo's Directional Coherence Map progressive sampler as a resumable schedule of evaluations."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from oracle.params import (
    Param,
    choice,
    confidence,
    flag,
    integer,
    number,
    optional_flag,
    power_of_two,
    share_or_auto,
)
from oracle.protocol import Sampler, SamplerError
from oracle.reconstruct import nearest_fill

from ._kernels import (
    boundary_coords_batch,
    boundary_crossings,
    boundary_range,
    boundary_tone_range,
    covered,
    inner_start_batch,
    new_pixels,
    overlay,
    paint_level,
    paint_smooth_quads,
    paint_split,
    pixels_at_batch,
    predict_points,
    segment_pixels,
    segment_transition,
    simplicity_batch,
    spacing_pixels,
    weakly_oriented,
)
from .blocks import corner_flat, elementary_level, lattice, quad_level, subdivision_levels
from .contour import LUMA
from .elements import EDGE, LAZY, SMOOTH
from .simplicity import tangent_difference
from .tail import Tail, residual_image

__all__ = ["DCMSampler", "DCMPaperSampler"]


def _split(tail_score, plan_score):
    """``tail_share='auto'``: the tail's share of the next cycle, its score's share of both (0.2 to 0.9)."""
    tot = tail_score + plan_score
    return 0.5 if tot <= 0 else min(max(tail_score / tot, 0.2), 0.9)


class DCMSampler(Sampler):
    """Directional Coherence Map sampler (Guo 1998).

    Regular subdivision down to elementary blocks, then iterations at block
    sizes ``block, block/2, ..., 1`` of classification, boundary evaluation in
    the order of Fig. 9 (a complex block's inner cross in the same round as
    the simple blocks' last spacing), simplicity tests, lazy boundary
    evaluation and oriented finite elements (a complex block is painted as
    its quads once their corners are evaluated). The whole run is one generator that yields
    batches of pixels to evaluate, so a checkpoint can fall anywhere.

    Parameters
    ----------
    tc : float
        Contrast threshold of block classification (Section 4.2).
    h : int
        Number of discretized directions over ``[0, pi)`` (Section 3.2).
    block : int
        Elementary block size, a power of two.
    lazy_tol : float
        Relative luminance tolerance of lazy boundary evaluation (Section 4.1).
    tm_factor : float
        First-order test threshold ``tm = tm_factor * |x1 - x0|`` (radians per pixel).
    use_lines, use_ids : bool or None
        Visible-line classification / object test: None = use if the
        reference has the data, True = require it, False = off.
    lazy, first_order, zero_order : bool
        Ablation switches for lazy boundary evaluation and the two luminance tests.
    noise_k : float
        Monte Carlo noise guard (not in the paper, whose RADIANCE renders
        were smooth): a luminance difference counts as contrast only if it
        exceeds ``noise_k`` standard errors of the difference of two
        evaluated pixels, from the oracle's ``noise()`` pooled over the
        evaluated pixels of the block and a one-block margin
        (classification, lazy deviation) or of its boundary (zero-order
        test), and a lazily evaluated corner deviates only if it also
        differs from the prediction by that much. 0, or an oracle without a
        noise estimate, gives the paper's tests exactly.
    abs_tc : float
        Dark-block floor (not in the paper): a block is an edge block by
        contrast only if its corner luminance range also exceeds ``abs_tc``
        times the image's mean luminance (the mean of the subdivision's
        corners). Mitchell's contrast is a ratio, so without it dark, noisy
        or textured blocks that hold little of the linear error take the
        budget; the noise guard does this where the oracle reports noise. 0
        gives the paper's test.
    probe : bool or None
        Centre probes of smooth elementary blocks (see :meth:`_probe`; not in
        the paper): None = only when there is no visible-line buffer, which
        is what marks features smaller than a block in the paper.
    probe_lum : float
        Probe only blocks whose corner luminance is at least this times the
        image mean.
    dense : float
        Blocks whose boundary luminance range exceeds ``dense`` times the
        image mean are evaluated in full after their tests (see
        :meth:`_dense`; not in the paper); 0 = off.
    peaks : float
        Isolated peaks (see :meth:`_isolated_peaks`; not in the paper): an
        elementary edge block whose ranking samples peak at more than
        ``peaks`` times the brightest subdivision corner around it is
        evaluated in full before the level's boundaries; 0 = off. Its test
        reads the ranking samples, so it acts only with ``chunks`` > 1.
    fill : {'coons', 'bilinear'}
        Smooth blocks (not in the paper, which paints them bilinear in their
        corners, Section 3.3): ``'coons'`` paints the Coons patch of the
        block's boundary, so the pixels its neighbours evaluated on the shared
        sides are used (bilinear when only the corners are evaluated).
    centres : bool
        Evaluate the centre of every elementary edge block right after the
        ranking pass (so, like ``peaks``, only with ``chunks`` > 1, which is
        what makes that pass) and paint untested edge blocks as their quads (see
        :meth:`_centres`; not in the paper). Off by default: it trades rel L1
        at low budgets for FLIP (docs/results/unseen-content.md).
    texture : float
        Untested elementary edge blocks without a direction (not in the
        paper): until its simplicity tests run, an edge block whose least
        directional discrepancy (Section 3.2) is at least ``texture`` times
        the mean over the ``h`` directions is painted as the Coons patch of
        its boundary (``fill``), not as an oriented element. On texture the
        LDD of a partial boundary is arbitrary and the element streaks
        across the block; a straight edge has one direction far below the
        others and keeps its element. 0 = off (the paper's elements).
    early_smooth : int
        After slice ``early_smooth`` (of ``chunks``) of the elementary edge
        blocks, evaluate the corners of the quads of every smooth elementary
        block (its side midpoints and centre, in seeded random order) and
        paint such a block as its four quads (not in the paper, where a
        smooth block's quads get their corners only in the next iteration's
        classification, after every edge block of the level; the
        classification then reuses these pixels). Smooth blocks hold most of
        the error of the renders past 8 % of the pixels while getting a few
        percent of them (docs/results/curve-diagnosis.md). 0 = off.
    descend : int
        After each of the first ``descend`` slices (``chunks``) of the
        elementary edge blocks, take its blocks' quads through the next
        iteration's lazy evaluation and edge-block round before the next slice
        (see :meth:`_descend`; not in the paper, whose iterations run level by
        level); 0 = off, ``chunks`` = every slice.
    tail : float
        Percentage of the pixels from which the residual tail runs
        (:mod:`dcm.tail`; not in the paper). Below it, the schedule is
        unchanged. From it on, single pixels are drawn where DCM's image is
        furthest off, and the image is DCM's corrected by their interpolated
        residuals. 0 = off (the default: on the Mitsuba suite it costs FLIP
        at 8 % and 30 %, docs/results/curve-diagnosis.md).
    tail_err, tail_gap : float
        Exponents of the tail's draw: the tile's mean residual, and the
        distance to the nearest evaluated pixel.
    tail_explore : float
        An unsampled tile's residual counts at least this many times the
        mean residual of the tail's pixels so far (0: its luminance range in
        DCM's image alone, so a flat tile is drawn only at a floor rate).
    tail_spread : float
        Share in ``[0, 0.95]`` of each tail batch given first to the pixels
        furthest from an evaluated one (farthest-point coverage), the rest
        drawn by residual and gap.
    tail_tone : bool
        The draw's residuals and ranges are of ``log(1 + luminance / mean)``
        (the mean of DCM's image at the switch): relative in bright regions
        and absolute in dark ones, as HDR-FLIP's exposures weigh an error,
        where luminance residuals follow rel L1 alone.
    tail_fine : bool
        The draw follows the mean residual of each half-size tile, shrunk
        toward its tile's mean (:class:`dcm.tail.Tail`), not of the tile
        (with ``tail_track``, the tile's alone).
    tail_track : bool
        A tile's residual is the error of the current image (DCM's corrected
        by the tail so far) at its last batch's pixels, not the residual
        against DCM's image of all of them: once the tail has corrected a
        tile, its draw weight falls.
    tail_share : float or 'auto'
        Share of the pixels after the switch that go to the tail; the rest
        continue DCM's schedule. ``'auto'`` sets each cycle's share from how
        wrong DCM's image was at each side's pixels of the last cycle
        (0.2 to 0.9).
    tail_judge : {'residual', 'current', 'change'}
        What ``tail_share='auto'`` weighs each side by: how wrong DCM's
        image was at its pixels (``'residual'``), how wrong the image (DCM's
        corrected by the tail) was there when the cycle began
        (``'current'``: a tail pixel where the tail has already corrected the
        image counts as little as it adds), or how much the image
        changed per pixel it spent (``'change'``). A pixel of DCM's schedule
        has a small residual of its own, being between evaluated boundary
        pixels, but it can refit a whole block's element; for a predictor
        that is right on average, the expected change an evaluation makes is
        the error it removes.
    tail_fill : {'pullpush', 'linear'}
        Interpolation of the residuals: pull-push over a 4x4 box (linear
        time), or Delaunay.
    tail_gain : bool
        Relative residuals (``value / base - 1``), so a correction never
        lights a pixel that DCM's image has black.
    order : {'contrast', 'random'}
        Order of edge blocks within an iteration (the paper does not say):
        by decreasing luminance range of their evaluated boundary pixels,
        or seeded random.
    order_tone : float
        With ``order='contrast'``, rank edge blocks by their boundary range
        over its maximum plus ``order_tone`` times the mean corner luminance
        (a relative contrast, as HDR-FLIP's exposures weigh an edge), not by
        the absolute range (not in the paper; 0 = off, the default: at 0.5
        the tune half's FLIP falls to 0.94-0.95 of ``dcm``'s at 6-10 %, its
        rel L1 rises 3-5 %, and museum's rel L1 at 6 % by 10 %,
        docs/results/curve-diagnosis.md). ``express`` then weighs these
        relative ranges too.
    chunks : int
        Edge blocks of one iteration are taken in this many slices in that
        order, each through the whole Fig. 9 sequence (1 = every block's
        spacing-4 pixels before any block's spacing-2 ones).
    express : float
        Elementary edge blocks that each hold at least this percentage of
        the edge blocks' summed boundary range (from their corners) go
        through the whole Fig. 9 sequence before the other blocks' spacing-4
        pass (not in the paper; 0 = off; at most ``100 / express`` blocks). A
        light source or a star holds most of the L1 error at 2-4 % (cornell
        at 2 %: 79 % of it in the brightest 1 % of the pixels), and the
        spacing-4 pass over every edge block delays its boundary.
    express_even : float
        An express block must also hold at least this many times an even
        share of the summed range (``1 / N`` of it, for ``N`` elementary edge
        blocks; not in the paper; 0 = no such condition). Either setting
        alone turns express on. Where a scene has few edge blocks, every one
        holds ``express`` % (test_directional_direct: 81 of 109 at 1 %), and
        express alone would skip the ranking pass there.
    rank : float
        Share in ``[0.01, 1]`` of the edge blocks, the strongest by their
        corners' range (a random share with ``order='random'``), that get the
        ranking pass (Fig. 9 (b) before any slice); the others get those
        pixels in their slice (not in the paper; 1 = all, the default: at 0.5
        the tune half's rel L1 at 4 % falls to 0.70 of ``dcm``'s, but its
        FLIP rises 3-13 % at 4-30 %, docs/results/curve-diagnosis.md).
    quads : {'full', 'cross'}
        How far a complex block's Fig. 9 (e)-(h) goes in its own round:
        ``'full'`` evaluates its quads' boundaries (its own boundary and its
        inner cross) to spacing 1; ``'cross'`` stops at the inner cross at
        the boundary's spacing and leaves the rest to the next iteration.
    confidence : int or 'auto'
        Passes per evaluation asked from the oracle (confidence relocation,
        Section 5): an integer c gives every evaluated pixel c times the base
        samples; ``'auto'`` lets the oracle's ``evaluate_adaptive`` decide per
        pixel by hierarchical sampling until a Student-t confidence interval on
        the luminance passes (Painter & Sloan's test: levels 2, 4, 8, ... passes
        up to the oracle's maximum; stop when ``t * s / sqrt(c) <= 0.05 |m| + 1e-4``).

    Attributes
    ----------
    stage : str
        Current stage of the schedule.
    stage_marks : dict
        ``end_subdivision``, ``end_{b}x{b}_boundaries``, ``end_{s}x{s}_edge_blocks``,
        ``end_{s}x{s}_blocks`` -> evaluated pixels when reached.
    counts : dict
        Block statistics per iteration (edge, complex, lazy, deviating, first-order evaluations).
    """

    name = "dcm"
    params = {
        "tc": Param(0.05, number(min=0)),
        "h": Param(8, integer(min=1, max=127)),
        "block": Param(8, power_of_two()),
        "lazy_tol": Param(0.01, number(min=0)),
        "tm_factor": Param(0.05, number(min=0)),
        "use_lines": Param(None, optional_flag()),
        "use_ids": Param(None, optional_flag()),
        "lazy": Param(True, flag()),
        "first_order": Param(True, flag()),
        "zero_order": Param(True, flag()),
        "confidence": Param(1, confidence()),
        "noise_k": Param(4.0, number(min=0)),
        "order": Param("contrast", choice("contrast", "random")),
        "chunks": Param(4, integer(min=1)),
        "express": Param(0.0, number(min=0, max=100)),
        "express_even": Param(0.0, number(min=0)),
        "rank": Param(1.0, number(min=0.01, max=1)),
        "order_tone": Param(0.0, number(min=0)),
        "quads": Param("full", choice("full", "cross")),
        "abs_tc": Param(0.03, number(min=0)),
        "probe": Param(None, optional_flag()),
        "probe_lum": Param(2.0, number(min=0)),
        "dense": Param(10.0, number(min=0)),
        "peaks": Param(2.0, number(min=0)),
        "fill": Param("coons", choice("coons", "bilinear")),
        "centres": Param(False, flag()),
        "descend": Param(0, integer(min=0)),
        "texture": Param(0.0, number(min=0, max=1)),
        "early_smooth": Param(0, integer(min=0)),
        "tail": Param(0.0, number(min=0, max=100)),
        "tail_err": Param(1.5, number(min=0)),
        "tail_gap": Param(2.0, number(min=0)),
        "tail_explore": Param(0.0, number(min=0)),
        "tail_track": Param(False, flag()),
        "tail_spread": Param(0.0, number(min=0, max=0.95)),
        "tail_tone": Param(False, flag()),
        "tail_fine": Param(False, flag()),
        "tail_share": Param("auto", share_or_auto(min=0.05)),
        "tail_judge": Param("residual", choice("residual", "current", "change")),
        "tail_fill": Param("pullpush", choice("linear", "pullpush")),
        "tail_gain": Param(True, flag()),
    }

    # slices of one chunk's first-order test; 4 chunks x 4 slices keep the 16 slices per level measured
    # below, with a third of the oracle requests of 16 per chunk (the live oracle pays ~80 ms a request)
    _FIRST_ORDER_CHUNKS = 4
    # the tail draws its pixels in batches of 1/_TAIL_BATCHES of the image, residual statistics updated between
    _TAIL_BATCHES = 128
    # an isolated peak is this many times its block's median sample (_isolated_peaks)
    _PEAK_OVER_MEDIAN = 8.0
    # isolated peaks take at most this share of the pixels evaluated before them, strongest first
    _PEAKS_SHARE = 0.25

    # -- setup -----------------------------------------------------------------------
    def _setup(self):
        self._check_confidence()
        cfg = self.config
        H, W = self.shape
        # A one-pixel-wide image has no blocks with four corners: DCM degenerates to evaluating
        # its pixels in order, with nearest-neighbour fill in between.
        self._degenerate = H < 2 or W < 2
        self.h = int(cfg["h"])
        self.block = int(cfg["block"])

        lines = self.lines
        if lines is not None and np.shape(lines) != (H, W):
            raise SamplerError(f"dcm: line buffer must have shape {(H, W)} like the work image, got {np.shape(lines)}")
        if cfg["use_lines"] is True and lines is None:
            raise SamplerError("dcm: use_lines=True but the reference has no line buffer ('line' channel)")
        if cfg["use_ids"] is True and not self.has_ids:
            raise SamplerError("dcm: use_ids=True but the reference has no object ids ('id' channel)")
        self.use_lines = lines is not None and cfg["use_lines"] is not False
        self.use_ids = self.has_ids and cfg["use_ids"] is not False
        if lines is None:
            self.notes.append("no line buffer: visible-line classification off")
        elif not self.use_lines:
            self.notes.append("use_lines=False: visible-line classification off")
        if not self.has_ids:
            self.notes.append("no id channel: object test off")
        elif not self.use_ids:
            self.notes.append("use_ids=False: object test off")
        if self.use_lines:
            sat = np.zeros((H + 1, W + 1), np.int32)
            sat[1:, 1:] = np.cumsum(np.cumsum(np.asarray(lines, bool), axis=0, dtype=np.int32), axis=1, dtype=np.int32)
            self._line_sat = sat

        self._vals = np.zeros((H, W, 3), np.float32)
        self._mask = np.zeros((H, W), np.bool_)
        # luminance standard error of evaluated pixels, 0 where unknown (exact)
        self._sig = np.zeros((H, W), np.float32)
        self._noise_k = float(cfg["noise_k"])
        self._ybar = 0.0  # mean corner luminance, set at the end of the subdivision
        self._abs_floor = 0.0  # abs_tc * _ybar
        noise = getattr(self.oracle, "noise", None)
        self._noise = noise if callable(noise) and self._noise_k > 0 else None
        self._sat_s2 = np.zeros((H + 1, W + 1), np.float64)
        self._sat_n = np.zeros((H + 1, W + 1), np.float64)
        self._sat_at = -1
        if self._noise_k > 0 and self._noise is None:
            self.notes.append("oracle has no noise estimate: contrast tests as in the paper")
        self._seen = np.zeros(H * W, np.bool_)  # scratch of _new
        self._ids = np.zeros((H, W) if self.use_ids else (1, 1), np.uint32)
        self._tree = subdivision_levels(self.shape, self.block)
        self._tree_cur = -1  # tree level whose corners are being evaluated
        self._levels = []  # iteration levels, coarsest first
        self._paint_from = 0  # earlier levels are fully covered by later ones
        self.counts = {}
        self.stage = "start"
        self._early = None  # quads of the next level begun by _descend
        self._smooth_early = False  # the smooth blocks' quad corners were asked for (early_smooth)
        self._queue = np.empty(0, np.int64)
        self._qpos = 0
        self._tail = None  # the residual tail once it has begun (dcm.tail)
        pct = float(cfg["tail"])
        self._tail_at = None if pct <= 0 else max(1, int(round(pct / 100 * H * W)))
        if self._degenerate:
            self.notes.append(f"{H}x{W} image has no 2x2 blocks: pixels evaluated in order")
            self._plan = iter([np.arange(H * W, dtype=np.int64)])
        else:
            self._plan = self._schedule()

    # -- evaluation ------------------------------------------------------------------
    def _evaluate(self, rows, cols):
        """The one door to radiance: the oracle, with the confidence setting when it is not 1."""
        return self.oracle.evaluate_relocated(rows, cols, self.config["confidence"])

    def _evaluate_flat(self, flat):
        flat = flat[~self._mask.ravel()[flat]]
        if flat.size == 0:
            return flat
        rows, cols = np.divmod(flat, self.shape[1])
        rgb, ids = self._evaluate(rows, cols)
        self._vals[rows, cols] = rgb
        self._mask[rows, cols] = True
        if self.use_ids:
            self._ids[rows, cols] = ids
        if self._noise is not None:
            sig = self._noise(rows, cols)
            if sig is None:
                self._noise = None
                self.notes.append("oracle has no noise estimate: contrast tests as in the paper")
            else:
                self._sig[rows, cols] = np.nan_to_num(sig, nan=0.0)
        return flat

    def _step(self, max_evals):
        while self.oracle.remaining > 0:
            if self._tail is not None:
                self._tail_step()
                return
            if self._tail_at is not None and not self._degenerate and self.oracle.n_evaluated >= self._tail_at:
                self._begin_tail()
                continue
            limit = self.oracle.remaining
            if self._tail_at is not None:
                limit = min(limit, self._tail_at - self.oracle.n_evaluated)
            if not self._plan_step(limit):
                self.finished = True
                return

    def _plan_step(self, limit):
        """Evaluate at most ``limit`` new pixels of DCM's schedule; False once it has nothing left."""
        goal = self.oracle.n_evaluated + limit
        while True:
            # the next batch is asked for before the budget is checked, so marks after the last pixel are set
            if self._qpos >= self._queue.size:
                try:
                    q = next(self._plan)
                except StopIteration:
                    self.stage = "done"
                    return False
                self._queue = np.asarray(q, np.int64)
                self._qpos = 0
                continue
            if self.oracle.n_evaluated >= goal or self.oracle.remaining <= 0:
                return True
            take = self._queue[self._qpos : self._qpos + (goal - self.oracle.n_evaluated)]
            done = self._evaluate_flat(take)
            if self._tail is not None and self._judge in ("residual", "current") and done.size:
                self._plan_new.append(done)
            self._qpos += take.size
        return True

    def _begin_tail(self):
        """Freeze DCM's image as the tail's base (``tail``; :mod:`dcm.tail`)."""
        H, W = self.shape
        self._mark("start_tail")  # ``stage`` goes on naming the stage of DCM's own schedule
        self._tail = Tail(self._reconstruct(), self._mask.copy(), tile=self.block, err_pow=self.config["tail_err"],
                          gap_pow=self.config["tail_gap"], batch=max(1, -(-H * W // self._TAIL_BATCHES)),
                          explore=self.config["tail_explore"], spread=self.config["tail_spread"],
                          tone=self.config["tail_tone"], fine=self.config["tail_fine"])
        self._tail_mask = np.zeros((H, W), np.bool_)
        self._tail_pred = None  # the image's radiance at the batch's pixels when it was drawn (tail_track)
        self._plan_at = self.oracle.n_evaluated  # pixels of DCM's own when the base was painted
        self._plan_n = self.oracle.n_evaluated
        self._owed = 0  # DCM's pixels due before the next tail batch (tail_share)
        self._plan_left = True
        self._plan_new = []  # DCM's pixels of the current cycle (tail_share='auto')
        self._share = 0.5 if self.config["tail_share"] == "auto" else float(self.config["tail_share"])
        self._judge = self.config["tail_judge"] if self.config["tail_share"] == "auto" else None
        self._judged = None  # (image, n_evaluated) at the last cut of a cycle (tail_judge='change')
        self._gain_tail = None  # the tail's last batch's image change per pixel
        self._cycle_img = None  # the image when the cycle's batch was drawn (tail_judge='current')
        if self._judge == "change":
            self._judged = (self._tail.base @ LUMA, self.oracle.n_evaluated)

    def _update_share(self):
        """``tail_share='auto'``: the tail's share of the next cycle from how wrong the base was at each side's pixels.

        Both sides' pixels of the last cycle are scored against the same base:
        the mean absolute luminance residual of the tail's batch and of the
        pixels DCM's schedule evaluated. The side whose pixels the base
        predicted worse gets the larger share (0.2 to 0.9).
        """
        new, self._plan_new = self._plan_new, []
        t = self._tail
        if not new or t.last_err is None:
            return
        flat = np.concatenate(new)
        r, c = np.divmod(flat, self.shape[1])
        if self._cycle_img is None:
            e_tail = t.last_err
            d = float(np.abs((self._vals[r, c] - t.base[r, c]) @ LUMA).mean())
        else:
            img = self._cycle_img.reshape(-1, 3)
            e_tail = float(np.abs((self._vals.reshape(-1, 3)[t.queue] - img[t.queue]) @ LUMA).mean())
            d = float(np.abs((self._vals[r, c] - img[flat]) @ LUMA).mean())
        self._share = _split(e_tail, d)

    def _image_change(self):
        """Mean absolute luminance change of the image since the last cut, per pixel spent; the image is cut anew."""
        img, n = self._reconstruct() @ LUMA, self.oracle.n_evaluated
        prev, self._judged = self._judged, (img, n)
        if prev is None or n <= prev[1]:
            return None
        return float(np.abs(img - prev[0]).sum()) / (n - prev[1])

    def _judge_after_plan(self):
        """``tail_judge='change'``: the change DCM's pixels of the cycle made, and the share from both sides."""
        g_plan = self._image_change()
        if self._gain_tail is not None and g_plan is not None:
            self._share = _split(self._gain_tail, g_plan)

    def _tail_base(self):
        """DCM's image of its own pixels now: the frozen base until DCM's schedule moves on (``tail_share``)."""
        t = self._tail
        if self._plan_n != self._plan_at:
            img = self._paint_image()
            own = self._mask & ~self._tail_mask
            overlay(img, self._vals, own)
            t.base = img
            self._plan_at = self._plan_n
        return t.base

    def _tail_step(self):
        t = self._tail
        while self.oracle.remaining > 0:
            if self._owed > 0 and self._plan_left:
                before = self.oracle.n_evaluated
                self._plan_left = self._plan_step(min(self._owed, self.oracle.remaining))
                spent = self.oracle.n_evaluated - before
                self._plan_n += spent
                self._owed = self._owed - spent if self._plan_left else 0
                continue
            if t.pos >= t.queue.size:
                if t.queue.size and not t.recorded:
                    t.record(t.queue, self._vals.reshape(-1, 3)[t.queue], pred=self._tail_pred)
                    self._owed = int(round(t.batch * (1.0 - self._share) / self._share))
                    if self._judge == "change":
                        self._gain_tail = self._image_change()  # the cut before it ended the last cycle
                    continue
                if self._judge == "change":
                    self._judge_after_plan()
                else:
                    self._update_share()
                self._tail_base()  # DCM's image now, which the next batch's residuals are measured against
                if t.next_batch(self._mask, self.rng).size == 0:
                    return
                self._tail_pred = None
                if self.config["tail_track"] or self._judge == "current":
                    img = residual_image(t.base, self._vals, self._mask, fill=self.config["tail_fill"],
                                         gain=self.config["tail_gain"])
                    if self.config["tail_track"]:
                        self._tail_pred = img.reshape(-1, 3)[t.queue]
                    if self._judge == "current":
                        self._cycle_img = img
            take = t.queue[t.pos : t.pos + self.oracle.remaining]
            self._evaluate_flat(take)
            self._tail_mask.ravel()[take] = True
            t.pos += take.size

    # -- helpers -----------------------------------------------------------------------
    def _new(self, flat):
        """Distinct, not yet evaluated pixels of ``flat`` in first-seen order."""
        return new_pixels(np.ascontiguousarray(flat, np.int64), self._mask.ravel(), self._seen)

    def _mark(self, name):
        self.stage_marks[name] = int(self.oracle.n_evaluated)

    def _luma(self, r, c):
        return self._vals[r, c] @ LUMA

    def _corner_luma(self, lv, idx):
        """(4, n) luminance of the corners of blocks ``idx``."""
        return np.stack([self._luma(lv.r0[idx], lv.c0[idx]), self._luma(lv.r0[idx], lv.c1[idx]),
                         self._luma(lv.r1[idx], lv.c0[idx]), self._luma(lv.r1[idx], lv.c1[idx])])

    def _contrast(self, g, lv, idx):
        """Mitchell contrast of the luminances ``g`` (k, n) of blocks ``idx`` above ``tc`` (Section 4.2),
        with the ``abs_tc`` floor and the noise guard."""
        mx = g.max(axis=0)
        mn = g.min(axis=0)
        den = mx + mn
        edge = (den > 0) & ((mx - mn) > self.config["tc"] * den) & ((mx - mn) > self._abs_floor)
        if self._noise is not None:
            edge &= (mx - mn) > self._noise_threshold(lv, idx)
        return edge

    def _contrast_edges(self, lv, idx):
        return self._contrast(self._corner_luma(lv, idx), lv, idx)

    def _probe(self, lv, edge):
        """Centre probes of smooth elementary blocks; a block whose centre breaks the contrast test is an edge block.

        Not in the paper, whose corner grid sees nothing smaller than the
        corner spacing unless a visible line marks it (Section 4.2); on
        content without lines (photographs, emitters) a lamp or a highlight
        inside a block is then interpolated away, and in linear error such
        features dominate. Only blocks whose corner luminance is at least
        ``probe_lum`` times the image mean are probed, brightest first: the
        L1 a missed feature costs grows with the block's level. The centre
        is a corner of the block's quads, so the 4x4 classification reuses it.
        The test is the classification's own (relative contrast ``tc``, the
        ``abs_tc`` floor, the noise guard) over the four corners and the centre.
        """
        W = self.shape[1]
        sm = np.nonzero(~edge)[0]
        if sm.size == 0 or self._ybar <= 0:  # a black corner grid gives no level to probe against
            return edge
        g = self._corner_luma(lv, sm)
        keep = g.mean(axis=0) >= float(self.config["probe_lum"]) * self._ybar
        sm, g = sm[keep], g[:, keep]
        order = np.argsort(-g.mean(axis=0), kind="stable")
        sm, g = sm[order], g[:, order]
        centre = self._centres(lv, sm)
        rc, cc = np.divmod(centre, W)
        yield self._new(centre)
        self._count(f"probed_{lv.size}", sm.size)
        hit = self._contrast(np.concatenate((g, self._luma(rc, cc)[None, :])), lv, sm)
        self._count(f"probe_edge_{lv.size}", hit.sum())
        edge = edge.copy()
        edge[sm[hit]] = True
        return edge

    def _noise_threshold(self, lv, idx):
        """``noise_k`` standard errors of the difference of two evaluated pixels of each block.

        The oracle's per-pixel estimate has few degrees of freedom (one for a
        reference's two halves), so the variance is pooled over every
        evaluated pixel of the block and of a one-block margin around it:
        with only the four corners, one block in ten on a smooth noisy wall
        drew an estimate under half the true one and became an edge block.
        """
        H, W = self.shape
        if self._sat_at != self.oracle.n_evaluated:
            for sat, a in ((self._sat_s2, np.where(self._mask, self._sig.astype(np.float64) ** 2, 0.0)),
                           (self._sat_n, self._mask)):
                sat[1:, 1:] = np.cumsum(np.cumsum(a, axis=0, dtype=np.float64), axis=1)
            self._sat_at = self.oracle.n_evaluated
        m = lv.size
        r0 = np.maximum(lv.r0[idx] - m, 0)
        c0 = np.maximum(lv.c0[idx] - m, 0)
        r1 = np.minimum(lv.r1[idx] + m, H - 1) + 1
        c1 = np.minimum(lv.c1[idx] + m, W - 1) + 1

        def box(t):
            return t[r1, c1] - t[r0, c1] - t[r1, c0] + t[r0, c0]

        s2 = np.maximum(box(self._sat_s2), 0.0) / np.maximum(box(self._sat_n), 1.0)
        return self._noise_k * np.sqrt(2 * s2)

    def _line_edges(self, lv, idx):
        """Blocks with a visible-line pixel anywhere in them, boundary included (Section 4.2)."""
        if not self.use_lines or idx.size == 0:
            return np.zeros(idx.size, bool)
        s = self._line_sat
        r0, r1, c0, c1 = lv.r0[idx], lv.r1[idx] + 1, lv.c0[idx], lv.c1[idx] + 1
        return (s[r1, c1] - s[r0, c1] - s[r1, c0] + s[r0, c0]) > 0

    def _order(self, lv, idx):
        """Edge blocks in seeded random order, then (``order='contrast'``) by decreasing boundary range."""
        return self._ranked(lv, idx)[0]

    def _ranked(self, lv, idx):
        """:meth:`_order`'s blocks and their boundary ranges (None for ``order='random'``)."""
        idx = idx[self.rng.permutation(idx.size)]
        if self.config["order"] == "random" or idx.size == 0:
            return idx, None
        rng_ = np.empty(idx.size)
        tone = float(self.config["order_tone"])
        if tone > 0:
            boundary_tone_range(lv.r0, lv.r1, lv.c0, lv.c1, idx, self._vals, self._mask, tone * self._ybar, rng_)
        else:
            boundary_range(lv.r0, lv.r1, lv.c0, lv.c1, idx, self._vals, self._mask, rng_)
        rank = np.argsort(-rng_, kind="stable")
        return idx[rank], rng_[rank]

    def _count(self, key, n):
        self.counts[key] = self.counts.get(key, 0) + int(n)

    # -- the schedule ------------------------------------------------------------------
    def _schedule(self):
        W = self.shape[1]
        b = self.block
        # 1. Regular subdivision (Section 2): corners as blocks are created.
        self.stage = "subdivision"
        for li, lv in enumerate(self._tree):
            if li == 0:
                order = np.arange(lv.n)
            else:
                # parents in a seeded random order so a partial level is spread over the image
                rank = np.empty(self._tree[li - 1].n, np.int64)
                rank[self.rng.permutation(rank.size)] = np.arange(rank.size)
                order = np.argsort(rank[lv.parent], kind="stable")
            self._tree_cur = li
            yield self._new(corner_flat(lv, order, W))
        self._mark("end_subdivision")
        # The image's luminance scale, from the corner grid (an unbiased spread of the image).
        self._ybar = float(self._luma(*np.nonzero(self._mask)).mean())
        self._abs_floor = float(self.config["abs_tc"]) * self._ybar

        # 2. First iteration at the elementary size: every block is in the pool.
        lv = elementary_level(self.shape, b)
        self._levels.append(lv)
        self.stage = f"{b}x{b}_boundaries"
        allb = np.arange(lv.n)
        edge = self._contrast_edges(lv, allb) | self._line_edges(lv, allb)
        # probes stand in for the visible lines that mark small features (None: only without lines)
        if self.config["probe"] or (self.config["probe"] is None and not self.use_lines):
            edge = yield from self._probe(lv, edge)
        lv.kind[edge] = EDGE
        self._count(f"edge_{b}", edge.sum())
        yield from self._boundary(lv, np.nonzero(edge)[0])
        self._mark(f"end_{b}x{b}_boundaries")

        s = b // 2
        while s >= 1:
            if self._levels[-1].size == s:  # begun by _descend
                lv, prev, early = self._levels[-1], self._levels[-2], self._early
            else:
                prev = self._levels[-1]
                lv = quad_level(prev, s)
                self._levels.append(lv)
                early = np.zeros(lv.n, np.bool_)
            pk = prev.kind[lv.parent]
            from_edge = pk != SMOOTH
            cplx = from_edge & prev.complex[lv.parent] & ~early
            simple = from_edge & ~prev.complex[lv.parent] & ~early
            self.stage = f"{s}x{s}_lazy"
            yield from self._edge_quads(prev, lv, np.nonzero(simple)[0], np.nonzero(cplx)[0])
            pool = np.nonzero(~from_edge)[0]
            hit = self._line_edges(lv, pool)
            lv.kind[pool[hit]] = EDGE
            self._count(f"edge_{s}_inherited", np.count_nonzero(lv.kind == EDGE))
            # Scheduling decision: the quads of edge blocks (and line-crossed
            # quads, known for free) are refined before the smooth pool is
            # reclassified, so the budget goes to discontinuities first; the
            # paper's "after processing all 4x4 edge blocks" is this mark.
            self.stage = f"{s}x{s}_edge_blocks"
            yield from self._boundary(lv, np.nonzero((lv.kind == EDGE) & ~early)[0])
            self._mark(f"end_{s}x{s}_edge_blocks")

            self.stage = f"{s}x{s}_classification"
            rest = pool[~hit]
            rest = rest[self.rng.permutation(rest.size)]
            yield self._new(corner_flat(lv, rest, W))
            new_edge = rest[self._contrast_edges(lv, rest)]
            lv.kind[new_edge] = EDGE
            self._count(f"edge_{s}_reclassified", new_edge.size)
            self.stage = f"{s}x{s}_blocks"
            yield from self._boundary(lv, new_edge)
            self._paint_from = len(self._levels) - 1
            self._mark(f"end_{s}x{s}_blocks")
            s //= 2

        # Every 1x1 block has had its corners evaluated; this is only a guard.
        self.stage = "final"
        yield np.nonzero(~self._mask.ravel())[0]

    # -- quads of edge blocks: priors and lazy boundary evaluation (Section 4.1, Fig. 6) --
    def _edge_quads(self, prev, lv, simple, cplx):
        """Quads of last iteration's edge blocks: all become edge blocks, lazy ones if confirmed.

        Every such quad keeps its parent's element ``f`` on its boundary as a
        prior, snapshotted before any new evaluation: unevaluated boundary
        pixels are ``f`` plus the linearly interpolated residual of the
        evaluated ones. For lazy quads this is the paper's "substitute f
        everywhere on the boundary except at the corners". Decision for the
        quads under normal boundary evaluation (complex parents, deviating
        quads): the paper interpolates their boundary from the evaluated
        pixels alone; for a deviating quad right after its creation (only
        corners known) that drops the parent's element. The residual form
        converges to the same evaluated boundary. (On the synthetic scenes
        the two differ by under 1 % of the error; for complex parents, whose
        inner cross is already at spacing 2, by under 0.5 % on office and
        museum at 20-50 %.)
        """
        H, W = self.shape
        h = self.h
        # children are stored grouped by parent, so a sorted index set is too
        idx = np.union1d(simple, cplx)
        if idx.size == 0:
            return
        per = lv.perimeters[idx].astype(np.int64)
        tot = int(per.sum())
        br = np.empty(tot, np.int64)
        bc = np.empty(tot, np.int64)
        boundary_coords_batch(lv.r0, lv.r1, lv.c0, lv.c1, idx, br, bc)
        owner = np.repeat(lv.parent[idx], per)
        pred = np.empty((tot, 3), np.float64)
        pldd = np.empty(tot, np.int64)
        predict_points(prev.r0, prev.r1, prev.c0, prev.c1, prev.ldd, prev.poff, prev.prior, self._vals,
                       self._mask, h, prev.max_perimeter, owner.astype(np.int64), br, bc, pred, pldd)
        starts = np.concatenate(([0], np.cumsum(per)[:-1]))
        # appended: the quads of a level can arrive in several calls (``descend``)
        base = lv.prior.shape[0]
        lv.prior = np.ascontiguousarray(np.concatenate((lv.prior, pred.astype(np.float32))))
        lv.poff[idx] = (starts + base).astype(np.int32)
        lv.kind[idx] = EDGE
        s = lv.size
        if not self.config["lazy"] or simple.size == 0:
            return
        # lazy boundary evaluation of the quads of simple edge blocks
        flat = br * W + bc
        was = self._mask.ravel()[flat].copy()
        is_simple = np.repeat(~prev.complex[lv.parent[idx]], per)
        r0 = np.repeat(lv.r0[idx], per)
        r1 = np.repeat(lv.r1[idx], per)
        c0 = np.repeat(lv.c0[idx], per)
        c1 = np.repeat(lv.c1[idx], per)
        is_corner = ((br == r0) | (br == r1)) & ((bc == c0) | (bc == c1)) & is_simple
        yield self._new(corner_flat(lv, simple[self.rng.permutation(simple.size)], W))
        # compare every corner evaluated just now with the parent's prediction
        y_eval = self._vals.reshape(-1, 3)[flat] @ LUMA
        y_pred = pred @ LUMA.astype(np.float64)
        tol = float(self.config["lazy_tol"])
        den = np.maximum(np.maximum(np.abs(y_eval), np.abs(y_pred)), 1e-6)
        diff = np.abs(y_eval - y_pred)
        dev = is_corner & ~was & (diff > tol * den)
        if self._noise is not None:
            # the prediction is built from evaluated pixels as noisy as the corner
            dev &= diff > np.repeat(self._noise_threshold(lv, idx), per)
        # "normal boundary evaluation is triggered for the blocks around the
        # deviating pixel" (Fig. 6d): every quad of a simple parent that has
        # a deviating pixel among its corners.
        dev_px = np.zeros(H * W, bool)
        dev_px[flat[dev]] = True
        sel = ~prev.complex[lv.parent[idx]]
        kids = idx[sel]
        deviating = dev_px[corner_flat(lv, kids, W).reshape(-1, 4)].any(axis=1)
        lazy = kids[~deviating]
        lv.kind[lazy] = LAZY
        lv.ldd[lazy] = pldd[starts[sel][~deviating]]
        self._count(f"lazy_{s}", lazy.size)
        self._count(f"deviating_{s}", int(deviating.sum()))

    # -- boundary evaluation (Section 5, Fig. 9) and simplicity tests (Section 4.3) ------
    def _boundary(self, lv, idx):
        """Boundary evaluation and tests of edge blocks ``idx``, each in the order of Fig. 9.

        Decision (the paper gives the per-block order, not the order across
        blocks): every block gets its spacing ``s/2`` pixels first (cheap, and
        they rank the block better than its corners), then the blocks go
        through the rest of Fig. 9 in ``chunks`` slices by decreasing boundary
        luminance range, so the budget reaches the discontinuities that cost
        the most L1 first. With one chunk in random order, every edge block
        got its spacing-2 pixels before any got spacing 1, and at 6 % DCM was
        still spreading its budget evenly over some 40-60 % of the blocks
        (measured in the ablation table of docs/results/office-museum.md).
        """
        if idx.size == 0:
            return
        nch = int(self.config["chunks"])
        idx, ranges = self._ranked(lv, idx)
        if nch > 1 and lv.size >= 4:
            if (self.config["express"] or self.config["express_even"]) and lv.size == self.block:
                fast = self._express_blocks(lv, idx, ranges)
                self._count("express", fast.size)
                if fast.size:
                    yield from self._boundary_part(lv, fast)
                    idx = idx[~np.isin(idx, fast)]
                    if idx.size == 0:
                        return
            # Fig. 9 (b) for every block first: cheap, and it ranks the blocks better than corners alone
            pre = idx
            if float(self.config["rank"]) < 1:
                pre = idx[:max(1, int(np.ceil(float(self.config["rank"]) * idx.size)))]
            buf = np.empty(int(lv.perimeters[pre].sum()), np.int64)
            n = spacing_pixels(lv.r0, lv.r1, lv.c0, lv.c1, pre, lv.size // 2, self.shape[1], buf)
            yield self._new(buf[:n])
            idx = self._order(lv, idx)
            if lv.size == self.block:
                yield from self._dense(lv, idx[self._isolated_peaks(lv, idx)], floor=False, key="peaks",
                                       cap=self._PEAKS_SHARE * self.oracle.n_evaluated)
                if self.config["centres"]:
                    yield self._new(self._centres(lv, idx))
        for k, part in enumerate(np.array_split(idx, min(nch, idx.size))):
            yield from self._boundary_part(lv, part)
            if k < int(self.config["descend"]) and lv.size == self.block:
                yield from self._descend(lv, part)
            if k + 1 == int(self.config["early_smooth"]) and lv.size == self.block:
                yield self._new(self._smooth_quad_corners(lv))

    def _express_blocks(self, lv, idx, rng_=None):
        """The blocks of ``idx`` that each hold ``express`` % or more of their summed boundary range,
        and ``express_even`` times an even share (``1 / idx.size``) of it or more.

        ``rng_``: those ranges, if :meth:`_ranked` has them.
        """
        if rng_ is None:
            rng_ = np.empty(idx.size)
            boundary_range(lv.r0, lv.r1, lv.c0, lv.c1, idx, self._vals, self._mask, rng_)
        tot = float(rng_.sum())
        if tot <= 0:
            return idx[:0]
        share = max(float(self.config["express"]) / 100, float(self.config["express_even"]) / idx.size)
        return idx[rng_ >= share * tot]

    def _boundary_part(self, lv, idx):
        W = self.shape[1]
        s = lv.size
        buf = np.empty(int(lv.perimeters[idx].sum()), np.int64)
        sp = s
        tested = False
        while True:
            n = spacing_pixels(lv.r0, lv.r1, lv.c0, lv.c1, idx, sp, W, buf)
            yield self._new(buf[:n])
            last = sp == 1
            if s >= 2 and not tested and (2 * sp < s or last):
                # Fig. 9: tests once the spacing is below the quad size; a
                # complex block then spreads its evaluations over its quads
                # (its inner cross now, the quads' own boundaries in the next
                # iteration) instead of finishing its own boundary.
                yield from self._simplicity(lv, idx, first=True, cross=None if last else sp)
                tested = True
                # a level's complex flags start False and complex blocks leave idx below, so these are new
                yield from self._dense(lv, idx)
                yield self._new(self._quad_boundaries(lv, idx[lv.complex[idx]]))
                if not last:
                    idx = idx[~lv.complex[idx]]
            elif tested and last:
                # the full boundary is known now: re-run the free tests on it
                yield from self._simplicity(lv, idx, first=False)
                yield self._new(self._quad_boundaries(lv, idx[lv.complex[idx]]))
            if last:
                break
            sp //= 2

    def _descend(self, prev, part):
        """The quads of one slice of elementary edge blocks through the next iteration's edge-block round now.

        Not in the paper, whose iterations go level by level: the quads of a
        complex block then wait until every weaker edge block of the level has
        its boundary, which on textured content is past 20 % of the pixels.
        Here they get the lazy evaluation and the edge-block round of the next
        iteration (``_edge_quads``, ``_boundary``) as soon as their slice is
        done; the next iteration then skips them (``_early``), and its smooth
        pool is classified after the whole level as before.
        """
        if self._levels[-1] is prev:
            self._levels.append(quad_level(prev, prev.size // 2))
            self._early = np.zeros(self._levels[-1].n, np.bool_)
        nxt = self._levels[-1]
        kids = np.nonzero(np.isin(nxt.parent, part))[0]
        pc = prev.complex[nxt.parent[kids]]
        stage, self.stage = self.stage, f"{nxt.size}x{nxt.size}_early"
        yield from self._edge_quads(prev, nxt, kids[~pc], kids[pc])
        self._early[kids] = True
        yield from self._boundary(nxt, kids[nxt.kind[kids] == EDGE])
        self.stage = stage

    def _smooth_quad_corners(self, lv):
        """Flat indices of the side midpoints and centres of the smooth blocks of ``lv`` (``early_smooth``).

        The corners of their quads (:func:`dcm.blocks.quad_level`), blocks in
        seeded random order so that a partial batch is spread over the image.
        """
        sm = np.nonzero(lv.kind == SMOOTH)[0]
        sm = sm[self.rng.permutation(sm.size)]
        half = lv.size // 2
        r0, r1 = lv.r0[sm].astype(np.int64), lv.r1[sm].astype(np.int64)
        c0, c1 = lv.c0[sm].astype(np.int64), lv.c1[sm].astype(np.int64)
        rm = np.where(r0 + half < r1, r0 + half, r1)
        cm = np.where(c0 + half < c1, c0 + half, c1)
        W = self.shape[1]
        pts = np.stack([r0 * W + cm, rm * W + c0, rm * W + cm, rm * W + c1, r1 * W + cm], axis=1)
        self._smooth_early = True
        return pts.ravel()

    def _centres(self, lv, idx):
        """Flat indices of the centres of blocks ``idx`` (``centres``; not in the paper).

        The centre is the corner the four quads share and the middle of the
        inner cross (Fig. 9 e), so a complex block needs it anyway. With it and
        the ranking samples (Fig. 9 b) an edge block has the corners of its
        four quads, and until its tests it is painted as those quads
        (:meth:`_paint`) instead of one element through eight boundary samples:
        a lattice at half the block spacing over every edge block, which FLIP
        rewards on texture, paid for by one pixel a block before the slices.
        """
        rc = (lv.r0[idx].astype(np.int64) + lv.r1[idx]) // 2
        cc = (lv.c0[idx].astype(np.int64) + lv.c1[idx]) // 2
        return rc * self.shape[1] + cc

    def _isolated_peaks(self, lv, idx):
        """Elementary edge blocks whose ranking samples show a peak brighter than everything around the block.

        Not in the paper. A star, a lamp or an emitter a pixel or two wide
        inside an 8x8 block is seen, if at all, as a halo on a few of the
        block's corners and boundary midpoints (Fig. 9 b), and without a
        visible line nothing evaluates the block's interior before the whole
        level's boundaries are done; by then the budget is gone, and in
        linear error such features can be most of the image. A block is
        taken when its samples' luminance range exceeds ``dense`` times the
        image mean, their maximum is over :attr:`_PEAK_OVER_MEDIAN` times
        their median, and over ``peaks`` times the brightest of the twelve
        subdivision corners around the block: the edge of a large light or a
        bright region has bright corners next to it and is left to the
        elements. The blocks taken are evaluated strongest first, up to
        :attr:`_PEAKS_SHARE` of the pixels evaluated so far: on a small image
        full of highlights they would otherwise be the whole budget.
        ``peaks=0`` turns it off.
        """
        k, pk = float(self.config["dense"]), float(self.config["peaks"])
        if k <= 0 or pk <= 0 or idx.size == 0:
            return np.zeros(idx.size, bool)
        r0, r1 = lv.r0[idx].astype(np.int64), lv.r1[idx].astype(np.int64)
        c0, c1 = lv.c0[idx].astype(np.int64), lv.c1[idx].astype(np.int64)
        rm, cm = (r0 + r1) // 2, (c0 + c1) // 2
        rr = np.stack([r0, r0, r0, rm, rm, r1, r1, r1])
        cc = np.stack([c0, cm, c1, c0, c1, c0, cm, c1])
        y = np.where(self._mask[rr, cc], self._luma(rr, cc), np.nan)
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns: blocks with no sample yet
            mx = np.nanmax(y, axis=0)
            rng_ = mx - np.nanmin(y, axis=0)
            med = np.nanmedian(y, axis=0)
        # the elementary level's corner lattice (all evaluated, blocks in raster order): the 4x4 corners
        # around each block, less its own 2x2
        rows, cols = lattice(self.shape[0], self.block), lattice(self.shape[1], self.block)
        grid = np.pad(self._luma(rows[:, None], cols[None, :]), 1, constant_values=-np.inf)
        win = np.lib.stride_tricks.sliding_window_view(grid, (4, 4))
        w = win[np.divmod(idx, cols.size - 1)].copy()
        w[:, 1:3, 1:3] = -np.inf
        ring = np.maximum(w.max(axis=(1, 2)), 0)
        return (rng_ > k * self._ybar) & (mx > self._PEAK_OVER_MEDIAN * np.maximum(med, 0)) & (mx > pk * ring)

    def _dense(self, lv, idx, *, floor=True, key="dense", cap=None):
        """Every pixel of tested edge blocks ``idx`` whose boundary luminance range exceeds ``dense`` times the image mean.

        Not in the paper. A lamp, a flame or a highlight a few pixels wide
        holds much of the image's linear error, and its block's quads wait
        for the whole level to finish before they are refined; such a block
        is evaluated in full right after its simplicity tests, strongest
        first. 0 turns it off (isolated peaks too). ``floor=False`` takes every
        block of ``idx`` (the isolated peaks, chosen by their own test),
        ``cap`` stops after that many pixels (at least one block), and
        ``key`` names the count.
        """
        k = float(self.config["dense"])
        if k <= 0 or idx.size == 0:
            return
        rng_ = np.empty(idx.size)
        boundary_range(lv.r0, lv.r1, lv.c0, lv.c1, idx, self._vals, self._mask, rng_)
        if floor:
            sel = rng_ > k * self._ybar
            idx, rng_ = idx[sel], rng_[sel]
        if idx.size == 0:
            return
        idx = idx[np.argsort(-rng_, kind="stable")]
        W = self.shape[1]
        h = (lv.r1[idx] - lv.r0[idx] + 1).astype(np.int64)
        w = (lv.c1[idx] - lv.c0[idx] + 1).astype(np.int64)
        n = h * w
        if cap is not None:
            keep = max(1, int(np.searchsorted(np.cumsum(n), cap, side="right")))
            idx, h, w, n = idx[:keep], h[:keep], w[:keep], n[:keep]
        blk = np.repeat(np.arange(idx.size), n)
        off = np.arange(blk.size) - np.repeat(np.cumsum(n) - n, n)
        dr, dc = np.divmod(off, w[blk])
        self._count(f"{key}_{lv.size}", idx.size)
        yield self._new((lv.r0[idx][blk] + dr) * W + lv.c0[idx][blk] + dc)

    def _quad_boundaries(self, lv, idx):
        """Flat indices of the boundaries of the quads of complex blocks ``idx`` at spacing 1 (``quads='full'``).

        Decision: the paper's complex sequence is (a), (b), (c), (e)-(h),
        four steps after the boundary's spacing 2 that put "evaluated pixels
        in the block interior". We end it with the quads' whole boundaries
        (the block's own and its inner cross at spacing 1) in the block's own
        round, so a block known to be complex is resolved before weaker edge
        blocks further down the order get their boundaries (the ablation table of
        docs/results/office-museum.md compares it with ``quads='cross'``). A 2x2 block's
        quads are pixels, left to the next iteration.
        """
        if self.config["quads"] != "full" or lv.size < 4 or idx.size == 0:
            return np.empty(0, np.int64)
        buf = np.empty(int(lv.perimeters[idx].sum()), np.int64)
        n = spacing_pixels(lv.r0, lv.r1, lv.c0, lv.c1, idx, 1, self.shape[1], buf)
        return np.concatenate((buf[:n], self._cross_pixels(lv, idx, 1)))

    def _cross(self, lv, idx, sp):
        """Inner cross of complex blocks ``idx`` at spacings ``s/2, s/4, ..., sp`` (Fig. 9 e-h)."""
        q = lv.size // 2
        while q >= sp and q >= 1 and idx.size:
            yield self._new(self._cross_pixels(lv, idx, q))
            q //= 2

    def _cross_pixels(self, lv, idx, q):
        """Flat indices of the inner cross of blocks ``idx`` at spacing ``q``.

        The cross is the row and column where the block splits into its quads
        (:func:`dcm.blocks.quad_level`), so these pixels lie on the quads'
        boundaries. Fig. 9 (e)-(h): once the boundary spacing of a complex
        block is below its quad size, its evaluations go to the boundaries
        of its quads. Decision: the cross is brought to the boundary's
        spacing as soon as the block is known to be complex (after the free
        tests, or after its slice of the first-order test), before the simple
        blocks' spacing-1 pass, so the quads reach the spacing of their
        parent's boundary while it is still the finest in the image; the
        quads' own spacing-1 pass and tests follow in the next iteration.
        """
        W = self.shape[1]
        if idx.size == 0:
            return np.empty(0, np.int64)
        half = lv.size // 2
        r0, r1 = lv.r0[idx].astype(np.int64), lv.r1[idx].astype(np.int64)
        c0, c1 = lv.c0[idx].astype(np.int64), lv.c1[idx].astype(np.int64)
        rm, cm = r0 + half, c0 + half
        k = q * np.arange(0, lv.size // q + 1, dtype=np.int64)[None, :]
        # cross row rm (where the block splits in rows) at columns c0 + k
        cols = c0[:, None] + k
        ok_r = (rm < r1)[:, None] & (cols <= c1[:, None])
        rows = r0[:, None] + k
        ok_c = (cm < c1)[:, None] & (rows <= r1[:, None])
        flat_r = (np.broadcast_to(rm[:, None], cols.shape) * W + cols)[ok_r]
        flat_c = (rows * W + np.broadcast_to(cm[:, None], rows.shape))[ok_c]
        return np.concatenate((flat_r, flat_c))

    def _simplicity(self, lv, idx, *, first, cross=None):
        """Simplicity tests of blocks ``idx``; with ``cross`` (the boundary spacing) complex blocks get their inner cross.

        The free tests (zero-order, object) run first; blocks they fail get
        their inner cross before the first-order test spends evaluations on
        the others, then the blocks failing the first-order test get theirs.
        """
        if idx.size == 0:
            return
        m = idx.size
        fz = np.zeros(m, np.bool_)
        fo = np.zeros(m, np.bool_)
        nchg = np.zeros(m, np.int64)
        x0r, x0c, x1r, x1c = (np.zeros(m, np.int64) for _ in range(4))
        t0s, t1s = np.zeros(m, np.float64), np.zeros(m, np.float64)
        tbs = np.zeros(m, np.float64)
        simplicity_batch(lv.r0, lv.r1, lv.c0, lv.c1, idx, self._vals, self._mask, self._ids, self.use_ids,
                         bool(self.config["zero_order"]), float(self.config["tc"]), lv.max_perimeter,
                         fz, fo, nchg, x0r, x0c, x1r, x1c, t0s, t1s, tbs, self._sig,
                         self._noise_k if self._noise is not None else 0.0)
        fail = fz | fo
        s = lv.size
        was_complex = lv.complex[idx].copy()
        # marked now so that reconstruct() paints the quads as their crosses arrive
        lv.complex[idx[fail]] = True
        if cross is not None:
            yield from self._cross(lv, idx[fail], cross)
        if first and self.config["first_order"]:
            hh = lv.r1[idx] - lv.r0[idx]
            ww = lv.c1[idx] - lv.c0[idx]
            cand = np.nonzero((nchg == 2) & ~fail & (hh >= 3) & (ww >= 3))[0]
            # Decision: the boundary pixels around every candidate's transitions
            # first (they lie on edges and sharpen every element at once), then
            # the inner-layer tangents in _FIRST_ORDER_CHUNKS slices of the
            # (randomly ordered) candidates, so that the blocks the test fails get
            # their cross while the others are still being tested rather than
            # after the whole test. Each block's own order is the paper's.
            # All in one slice, or slices without the boundary pixels first, measured worse.
            parts = np.array_split(cand, min(self._FIRST_ORDER_CHUNKS, cand.size)) if cand.size else []
            before = self.oracle.n_evaluated
            if cand.size:
                yield self._new(self._transition_pixels(lv, idx[cand], t0s[cand], t1s[cand]))
            for part in parts:
                f1 = yield from self._first_order(lv, idx[part], x0r[part], x0c[part], x1r[part], x1c[part],
                                                  t0s[part], t1s[part], tbs[part])
                fail[part] |= f1
                lv.complex[idx[part[f1]]] = True
                self._count(f"first_order_evals_{s}", self.oracle.n_evaluated - before)
                self._count(f"first_order_fail_{s}", f1.sum())
                if cross is not None:
                    yield from self._cross(lv, idx[part[f1]], cross)
                before = self.oracle.n_evaluated
        self._count(f"zero_order_fail_{s}", fz.sum())
        self._count(f"object_fail_{s}", fo.sum())
        newly = fail & ~was_complex
        lv.tested[idx] = True
        self._count(f"complex_{s}", newly.sum())

    def _transition_pixels(self, lv, blocks, t0s, t1s):
        """Flat indices of the boundary pixels around both transitions of each block (first-order test)."""
        W = self.shape[1]
        blk = np.repeat(blocks, 2)
        P = lv.perimeters[blk].astype(np.int64)
        # contour parameter between the end 1-pixel and its evaluated 0-neighbour
        center = np.stack([t0s, t1s], axis=1).ravel()
        ks = np.floor(center).astype(np.int64)[:, None] + np.arange(-1, 3)[None, :]
        ks %= P[:, None]
        br = np.empty(ks.size, np.int64)
        bc = np.empty(ks.size, np.int64)
        self._pixels_at(lv, np.repeat(blk, ks.shape[1]), ks.ravel(), br, bc)
        return br * W + bc

    def _first_order(self, lv, blocks, x0r, x0c, x1r, x1c, t0s, t1s, tbs):
        """Tangents from the inner layer; evaluations count (Section 4.3). Returns the fail flags.

        Transition points are located to a fraction of a pixel where the
        luminance crosses ``tb`` between evaluated neighbours, on the boundary
        and on the inner layer. The paper works "at pixel resolution"; with
        one layer between ``x0`` and ``x0'`` that quantizes tangents by up to
        45 degrees, so straight edges would fail ``tm = 0.05 |x1 - x0|`` rad
        and corners could pass. To locate the boundary crossing, the three
        boundary pixels around each transition (of a boundary still at
        spacing 2) are evaluated first; a simple block evaluates them in
        Fig. 9 (d) anyway.
        """
        W = self.shape[1]
        blk = np.repeat(blocks, 2)
        xr = np.stack([x0r, x1r], axis=1).ravel()
        xc = np.stack([x0c, x1c], axis=1).ravel()
        tb = np.repeat(tbs, 2)
        P = lv.perimeters[blk].astype(np.int64)
        center = np.stack([t0s, t1s], axis=1).ravel()
        yield self._new(self._transition_pixels(lv, blocks, t0s, t1s))
        pr = np.empty(blk.size)
        pc = np.empty(blk.size)
        boundary_crossings(lv.r0, lv.r1, lv.c0, lv.c1, blk, center % P, tb, self._vals, self._mask,
                           lv.max_perimeter, pr, pc)
        pts = np.stack([pr, pc], axis=1)
        start = np.empty(blk.size, np.int64)
        inner_start_batch(lv.r0, lv.r1, lv.c0, lv.c1, blk, xr, xc, start)
        inner_p = 2 * ((lv.r1[blk] - lv.r0[blk] - 2) + (lv.c1[blk] - lv.c0[blk] - 2))
        jmax = np.minimum(max(1, lv.size // 2), (inner_p - 1) // 2)
        found = np.zeros(blk.size, np.bool_)
        fr = np.zeros(blk.size, np.float64)
        fc = np.zeros(blk.size, np.float64)
        for j in range(1, int(jmax.max()) + 1):
            act = np.nonzero(~found & (jmax >= j))[0]
            if act.size == 0:
                break
            buf = np.empty(act.size * (2 * j + 1), np.int64)
            k = segment_pixels(lv.r0, lv.r1, lv.c0, lv.c1, blk[act], start[act], j, W, buf)
            yield self._new(buf[:k])
            f = found[act].copy()
            r_ = fr[act].copy()
            c_ = fc[act].copy()
            segment_transition(lv.r0, lv.r1, lv.c0, lv.c1, blk[act], start[act], j, tb[act], self._vals, f, r_, c_)
            found[act] = f
            fr[act] = r_
            fc[act] = c_
        inner = np.where(found[:, None], np.stack([fr, fc], axis=1), np.nan)
        x0, x1 = pts[0::2], pts[1::2]
        m01 = tangent_difference(x0, inner[0::2], x1, inner[1::2])
        tm = float(self.config["tm_factor"]) * np.hypot(*(x1 - x0).T)
        return m01 > tm

    @staticmethod
    def _pixels_at(lv, blk, ks, out_r, out_c):
        pixels_at_batch(lv.r0, lv.r1, lv.c0, lv.c1, blk, ks, out_r, out_c)

    # -- reconstruction ----------------------------------------------------------------
    def _reconstruct(self):
        H, W = self.shape
        if self.oracle.n_evaluated >= self.oracle.n_pixels and self._mask.all():
            return self._vals.copy()
        if self._degenerate:
            if not self._mask.any():
                return np.zeros((H, W, 3), np.float32)
            rows, cols = np.nonzero(self._mask)
            return nearest_fill(rows, cols, self._vals[rows, cols], self.shape)
        if self._tail is not None:
            return residual_image(self._tail_base(), self._vals, self._mask, fill=self.config["tail_fill"],
                                  gain=self.config["tail_gain"])
        img = self._paint_image()
        overlay(img, self._vals, self._mask)
        return img

    def _paint_image(self):
        img = np.zeros(self.shape + (3,), np.float32)
        if not self._levels:
            self._paint_tree(img)
        else:
            self._paint_levels(img, self._levels[self._paint_from :])
        return img

    def _paint_levels(self, img, levels):
        """Coarse to fine; a block whose children are all painted is skipped."""
        for i, lv in enumerate(levels):
            skip = np.zeros(lv.n, np.bool_)
            if i + 1 < len(levels):
                nxt = levels[i + 1]
                nchild = np.bincount(nxt.parent, minlength=lv.n)
                covered(nxt.r0, nxt.r1, nxt.c0, nxt.c1, nxt.parent, self._mask, nchild, skip)
            if lv.size == 1:
                continue  # a painted 1x1 block is four evaluated corners: the overlay draws it
            self._paint(img, lv, skip)

    def _paint(self, img, lv, skip):
        kind = lv.kind
        ratio = float(self.config["texture"])
        if ratio > 0 and lv.size == self.block:
            # ``texture``: untested edge blocks without a direction are painted as smooth blocks
            cand = np.nonzero((lv.kind != SMOOTH) & ~lv.tested & ~lv.complex & ~skip)[0]
            weak = np.zeros(cand.size, np.bool_)
            weakly_oriented(lv.r0, lv.r1, lv.c0, lv.c1, cand, self._vals, self._mask, lv.prior, lv.poff, self.h,
                            lv.max_perimeter, ratio, weak)
            kind = kind.copy()
            kind[cand[weak]] = SMOOTH
        paint_level(img, lv.r0, lv.r1, lv.c0, lv.c1, kind, lv.ldd, lv.poff, lv.prior, self._vals,
                    self._mask, self.h, lv.max_perimeter, skip, self.config["fill"] == "coons")
        if self._smooth_early and lv.size == self.block:
            sm = np.nonzero((lv.kind == SMOOTH) & ~skip)[0]
            paint_smooth_quads(img, lv.r0, lv.r1, lv.c0, lv.c1, sm, lv.size // 2, self._vals, self._mask,
                               lv.max_perimeter)
        split = lv.complex
        if self.config["centres"] and lv.size == self.block:
            # untested edge blocks with their centres (_centres) go as their quads too
            split = lv.complex | ((lv.kind != SMOOTH) & ~lv.tested)
        if lv.size >= 2 and split.any():
            paint_split(img, lv.r0, lv.r1, lv.c0, lv.c1, lv.kind, split, skip, lv.size // 2, self._vals,
                        self._mask, self.h, lv.max_perimeter)

    def _paint_tree(self, img):
        if self._tree_cur < 0:
            return
        root = self._tree[0]
        r0, r1, c0, c1 = int(root.r0[0]), int(root.r1[0]), int(root.c0[0]), int(root.c1[0])
        if not (self._mask[r0, c0] and self._mask[r0, c1] and self._mask[r1, c0] and self._mask[r1, c1]):
            # before the root exists: the mean of what is known, so the image is defined everywhere
            if self._mask.any():
                img[:] = self._vals[self._mask].mean(axis=0)
            return
        # levels before the current one are complete; the last complete one covers everything below it
        self._paint_levels(img, self._tree[max(self._tree_cur - 1, 0) : self._tree_cur + 1])


class DCMPaperSampler(DCMSampler):
    """The paper's DCM procedure exactly: its tests, a plain level order, ``quads='cross'``, no noise guard.

    The same schedule as :class:`DCMSampler` with every departure from the
    paper switched off by default: ``noise_k=0`` (Section 4.2's contrast
    and Section 4.3's zero-order test as written), ``order='random',
    chunks=1`` (each spacing of Fig. 9 over all edge blocks of a level
    before the next), ``quads='cross'`` (a complex block's quads wait for
    the next iteration), and none of the small-feature or dark-block
    mechanisms. Every parameter can still be set, as for ``dcm``.
    """

    name = "dcm-paper"
    # dcm's declarations with the paper's values as defaults; the checks are dcm's own.
    _PAPER = {"noise_k": 0.0, "order": "random", "chunks": 1, "quads": "cross", "abs_tc": 0.0, "probe": False,
              "dense": 0.0, "peaks": 0.0, "fill": "bilinear", "tail": 0.0}
    params = {**DCMSampler.params,
              **{k: dataclasses.replace(DCMSampler.params[k], default=v) for k, v in _PAPER.items()}}
