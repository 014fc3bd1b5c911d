"""Scene suites: the ``scenes`` list of a matrix resolved into labelled scenes.

An entry of ``scenes`` is one of

* a built-in scene name (``"office"``);
* a ``.xml`` (Mitsuba scene) or ``.exr`` (reference or photograph) file;
* a directory: every ``.exr`` and ``.xml`` file directly inside it (not in
  its subfolders; use a ``**`` glob for those);
* a glob (``"photos/*.exr"``, ``"data/**/*.exr"``): every ``.exr`` and ``.xml``
  file it matches.

Paths are relative to a base folder (the config file's folder, or the current
directory for ``--scene``). A directory or glob that matches no scene file is
an error, as is a missing file or an unknown name.

Labels: a built-in scene keeps its name; a file is labelled by its path
relative to the base without the suffix, shortened to the fewest trailing
folders that keep every label of the suite distinct (``Desk`` alone when only
one file has that stem, ``cbox/scene`` and ``sponza/scene`` for two
``scene.xml``).
"""

from __future__ import annotations

import dataclasses
import glob
import os
from pathlib import Path

from oracle.errors import ConfigError
from oracle.rendering.scenes import SCENES

from bench.run.sources import scene_source

__all__ = ["SCENE_SUFFIXES", "SuiteScene", "resolve_scenes", "matrix_sources"]

SCENE_SUFFIXES = (".exr", ".xml")
_GLOB_CHARS = set("*?[")


@dataclasses.dataclass(frozen=True)
class SuiteScene:
    """One resolved scene: its label, what to load (a built-in name or an absolute path) and the entry it came from."""

    label: str
    scene: str
    entry: str


def _is_scene_file(path):
    return path.is_file() and path.suffix.lower() in SCENE_SUFFIXES


def _missing_folder(full):
    """The first folder of ``full`` (up to any glob character) that does not exist, or None."""
    parts = Path(full).parts
    at = Path(parts[0])
    for part in parts[1:]:
        if _GLOB_CHARS & set(part):
            return None
        at = at / part
        if not at.exists():
            return at if not at.suffix.lower() in SCENE_SUFFIXES else None
    return None


def _expand(entry, base, builtins):
    """The (scene, is_file) items of one entry, in a stable order."""
    if entry in builtins:
        return [(entry, False)]
    path = Path(entry).expanduser()
    full = path if path.is_absolute() else base / path
    missing = _missing_folder(full) if ("/" in entry or os.sep in entry) else None
    if missing is not None:
        raise ConfigError(f"scenes: {entry!r} needs folder {os.path.normpath(missing)}, which does not exist "
                          f"(paths are relative to {base})")
    if _GLOB_CHARS & set(entry):
        found = sorted(Path(p) for p in glob.glob(str(full), recursive=True))
        files = [p for p in found if _is_scene_file(p)]
        if not files:
            raise ConfigError(f"scenes: {entry!r} matches no .exr or .xml file (relative to {base})")
        return [(str(p.resolve()), True) for p in files]
    if full.is_dir():
        files = sorted(p for p in full.iterdir() if _is_scene_file(p))
        if not files:
            raise ConfigError(f"scenes: directory {entry!r} holds no .exr or .xml file (relative to {base})")
        return [(str(p.resolve()), True) for p in files]
    if entry.lower().endswith(SCENE_SUFFIXES):
        if not full.is_file():
            raise ConfigError(f"scene file {entry!r} does not exist (relative to {base})")
        return [(str(full.resolve()), True)]
    raise ConfigError(f"unknown scene {entry!r}; valid scenes: {', '.join(builtins)} "
                      "(or a .xml or .exr file, a directory or a glob)")


def _labels(paths, base, taken):
    """Shortest distinct labels from the paths relative to ``base`` (suffix dropped)."""
    parts = {}
    for p in paths:
        rel = os.path.relpath(p, base)
        pieces = [q for q in Path(rel).parts if q not in (os.curdir, os.pardir)] or [Path(p).name]
        parts[p] = (pieces[:-1] + [Path(pieces[-1]).stem], pieces)
    depth = {p: 1 for p in paths}

    def label(p):
        stemmed, _ = parts[p]
        return "/".join(stemmed[-depth[p]:])

    while True:
        seen = {}
        for p in paths:
            seen.setdefault(label(p), []).append(p)
        clash = [p for lab, ps in seen.items() if len(ps) > 1 or lab in taken for p in ps]
        grow = [p for p in clash if depth[p] < len(parts[p][0])]
        if not grow:
            break
        for p in grow:
            depth[p] += 1
    out = {p: label(p) for p in paths}
    counts = {}
    for lab in out.values():
        counts[lab] = counts.get(lab, 0) + 1
    for p, lab in out.items():
        if counts[lab] > 1 or lab in taken:
            out[p] = "/".join(parts[p][1])  # e.g. scene.exr beside scene.xml: keep the suffix
    return out


def resolve_scenes(entries, *, base=None):
    """Resolve a ``scenes`` list into labelled scenes (module docstring).

    Parameters
    ----------
    entries : sequence of str
        Built-in names, ``.xml``/``.exr`` files, directories and globs.
    base : str or Path, optional
        Folder relative paths start from; default the current directory.

    Returns
    -------
    scenes : tuple of SuiteScene
        In entry order, each scene once (the first entry that names it wins).

    Raises
    ------
    ConfigError
        An entry that names nothing, with the entry and the base folder.
    """
    if isinstance(entries, (str, Path)):
        entries = [entries]
    base = Path.cwd() if base is None else Path(base).resolve()
    items = []
    seen = set()
    for entry in entries:
        text = str(entry).strip()
        if not text:
            raise ConfigError("scenes: empty entry; expected a built-in name, a file, a directory or a glob")
        for scene, is_file in _expand(text, base, SCENES):
            if scene not in seen:
                seen.add(scene)
                items.append((scene, is_file, text))
    if not items:
        raise ConfigError("scenes: expected at least one scene")
    builtin_labels = {s for s, is_file, _ in items if not is_file}
    labels = _labels([s for s, is_file, _ in items if is_file], base, builtin_labels)
    return tuple(SuiteScene(labels[s] if is_file else s, s, e) for s, is_file, e in items)


def matrix_sources(matrix):
    """The :class:`bench.run.sources.SceneSource` of each scene of a :class:`bench.run.config.Matrix`, with its label and entry.

    Returns
    -------
    sources : list of SceneSource
    """
    out = []
    labels = matrix.scene_labels or (None,) * len(matrix.scenes)
    entries = matrix.scene_entries or (None,) * len(matrix.scenes)
    for scene, label, entry in zip(matrix.scenes, labels, entries):
        src = scene_source(scene, quality=matrix.quality)
        out.append(dataclasses.replace(src, label=label or src.label, entry=entry or str(scene)))
    return out
