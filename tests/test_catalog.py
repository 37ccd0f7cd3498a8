"""World lookup by name: the search order of the worlds directories and the errors."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from ebapf_sim import catalog
from ebapf_sim.world import WorldError
from tests.conftest import ROOT


@pytest.fixture
def two_dirs(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        d.mkdir()
        (d / "shared.toml").write_text("")
    (b / "only_b.toml").write_text("")
    return a, b


def test_a_name_is_found_in_the_first_directory_that_has_it(two_dirs):
    a, b = two_dirs
    assert catalog.find_world("shared", [a, b]) == a / "shared.toml"
    assert catalog.find_world("shared", [b, a]) == b / "shared.toml"
    assert catalog.find_world("only_b", [a, b]) == b / "only_b.toml"


def test_paths_are_returned_as_given(tmp_path, two_dirs):
    a, _ = two_dirs
    assert catalog.find_world(str(a / "shared.toml"), []) == a / "shared.toml"
    assert catalog.find_world("sub/missing.toml", [a]) == Path("sub/missing.toml")  # the loader says so
    assert catalog.find_world("missing.toml", [a]) == Path("missing.toml")


def test_an_unknown_name_is_one_line_with_the_closest_name(two_dirs):
    a, b = two_dirs
    with pytest.raises(WorldError) as info:
        catalog.find_world("only_c", [a, b])
    assert str(info.value) == f"only_c: file: no such file, and no world of that name in {a}, {b} " \
                              "(did you mean 'only_b'?)"
    with pytest.raises(WorldError, match="no worlds directory"):
        catalog.find_world("only_c", [])


def test_search_order_cwd_then_env_then_checkout(tmp_path, monkeypatch, two_dirs):
    a, b = two_dirs
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv(catalog.ENV_VAR, os.pathsep.join([str(a), str(tmp_path / "nonexistent"), str(b)]))
    assert catalog.world_dirs() == [a, b, ROOT / "worlds"]  # no ./worlds here; missing entries are skipped
    (tmp_path / "worlds").mkdir()
    assert catalog.world_dirs() == [tmp_path / "worlds", a, b, ROOT / "worlds"]
    assert catalog.default_worlds_dir() == tmp_path / "worlds"
    assert catalog.find_world("only_b") == b / "only_b.toml"
    assert catalog.find_world("paper_wall_gap") == ROOT / "worlds" / "paper_wall_gap.toml"


def test_checkout_worlds_is_the_repository_directory():
    assert catalog.checkout_worlds() == ROOT / "worlds"
