"""The in-tree plugin table matches pyproject.toml's entry points, so a source tree and an install agree."""

import tomllib
from pathlib import Path

from bench import registry


def test_builtin_table_is_pyproject_entry_points():
    with open(Path(__file__).resolve().parents[1] / "pyproject.toml", "rb") as fh:
        eps = tomllib.load(fh)["project"]["entry-points"]
    assert registry.BUILTIN[registry.SAMPLER_GROUP] == eps[registry.SAMPLER_GROUP]
    assert registry.BUILTIN[registry.RECONSTRUCTOR_GROUP] == eps[registry.RECONSTRUCTOR_GROUP]


def test_dcm_paper_is_registered_without_reinstall():
    assert "dcm-paper" in registry.sampler_names()
    assert registry.make_sampler("dcm-paper").spec == "dcm-paper"
