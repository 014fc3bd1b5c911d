"""The reference cache: keyed by a hash, renders nothing on a second request, safe under a race."""

from __future__ import annotations

import json
import multiprocessing
import re
import time
from pathlib import Path

import numpy as np
import pytest

from oracle import Reference
from oracle.io.cache import cache_dir, cache_paths, cached_reference, key_digest

KEY = {"scene": "cornell", "width": 12, "height": 9, "spp": 4, "seed": 1, "renderer": "mitsuba 3.9.1"}


def make_ref(seed=0):
    rng = np.random.default_rng(seed)
    return Reference(
        radiance=rng.random((9, 12, 3), dtype=np.float32),
        ids=rng.integers(0, 2**32, (9, 12), dtype=np.uint64).astype(np.uint32),
        lines=rng.random((9, 12)) > 0.7,
        meta={"scene": "cornell", "spp": 4},
    )


class Counting:
    def __init__(self, seed=0):
        self.calls = 0
        self.seed = seed

    def __call__(self):
        self.calls += 1
        return make_ref(self.seed)


def test_cache_dir_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("DCM_BENCH_CACHE", str(tmp_path / "c"))
    assert cache_dir() == tmp_path / "c"
    monkeypatch.delenv("DCM_BENCH_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "dcm-bench"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_dir() == tmp_path / "home" / ".cache" / "dcm-bench"


def test_second_request_renders_nothing(tmp_path):
    produce = Counting()
    ref1, path1 = cached_reference(KEY, produce, cache_dir=tmp_path)
    ref2, path2 = cached_reference(dict(reversed(list(KEY.items()))), produce, cache_dir=tmp_path)
    assert produce.calls == 1
    assert path1 == path2
    assert re.fullmatch(r"cornell-[0-9a-f]{16}\.exr", path1.name)
    assert path1.name == f"cornell-{key_digest(KEY)[:16]}.exr"
    np.testing.assert_array_equal(ref1.radiance, make_ref().radiance)
    np.testing.assert_array_equal(ref2.ids, make_ref().ids)
    np.testing.assert_array_equal(ref2.lines, make_ref().lines)
    assert json.loads(path1.with_suffix(".json").read_text()) == KEY
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.endswith(".lock")) == [
        path1.with_suffix(".exr").name, path1.with_suffix(".json").name]


def test_default_directory_comes_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("DCM_BENCH_CACHE", str(tmp_path / "env"))
    _, path = cached_reference(KEY, Counting())
    assert path.parent == tmp_path / "env"


def test_any_change_in_the_key_is_another_file(tmp_path):
    produce = Counting()
    _, a = cached_reference(KEY, produce, cache_dir=tmp_path)
    _, b = cached_reference({**KEY, "spp": 8}, produce, cache_dir=tmp_path)
    _, c = cached_reference({k: v for k, v in KEY.items() if k != "scene"}, produce, cache_dir=tmp_path)
    assert produce.calls == 3 and len({a, b, c}) == 3
    assert c.name.startswith("ref-")


def test_key_digest_is_canonical():
    assert key_digest({"a": 1, "b": [1, 2]}) == key_digest({"b": (1, 2), "a": np.int64(1)})
    assert key_digest({"a": 1}) != key_digest({"a": 1.5})
    with pytest.raises(ValueError, match="key"):
        key_digest({"a": object()})
    with pytest.raises(ValueError, match="key must be a dict"):
        key_digest([1, 2])


def test_scene_names_are_sanitised_for_file_names(tmp_path):
    exr, js = cache_paths({"scene": "../my scene/x"}, cache_dir=tmp_path)
    assert exr.parent == tmp_path and "/" not in exr.name and " " not in exr.name
    assert js.suffix == ".json"


def test_unreadable_cache_entry_is_produced_again(tmp_path, capsys):
    produce = Counting()
    _, path = cached_reference(KEY, produce, cache_dir=tmp_path)
    path.write_bytes(b"garbage")
    ref, again = cached_reference(KEY, produce, cache_dir=tmp_path)
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("dcm-bench: ignoring unreadable cache entry"), err
    assert produce.calls == 2 and again == path
    np.testing.assert_array_equal(ref.radiance, make_ref().radiance)


def test_produce_must_return_a_reference(tmp_path):
    with pytest.raises(TypeError, match="must return a Reference"):
        cached_reference(KEY, lambda: np.zeros((2, 2, 3)), cache_dir=tmp_path)
    assert not cache_paths(KEY, cache_dir=tmp_path)[0].exists()


def _race_worker(root, log, barrier):
    def produce():
        with open(log, "a") as fh:
            fh.write("produced\n")
        time.sleep(0.3)  # hold the lock long enough that the other process must wait on it
        return make_ref()

    barrier.wait()
    ref, _ = cached_reference(KEY, produce, cache_dir=root)
    return ref.digest()


def _race_entry(root, log, barrier, queue):
    queue.put(_race_worker(root, log, barrier))


def test_two_processes_racing_produce_once(tmp_path):
    ctx = multiprocessing.get_context("fork")
    barrier = ctx.Barrier(2)
    queue = ctx.Queue()
    log = tmp_path / "log.txt"
    procs = [ctx.Process(target=_race_entry, args=(tmp_path / "cache", log, barrier, queue)) for _ in range(2)]
    for p in procs:
        p.start()
    digests = [queue.get(timeout=60) for _ in procs]
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    assert log.read_text().count("produced") == 1
    assert digests[0] == digests[1] == make_ref().digest()
    assert not list(Path(tmp_path / "cache").glob("*.tmp"))
