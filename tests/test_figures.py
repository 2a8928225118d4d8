"""planner.figures and ``planner figures``: the output folder, and the notes on the figures."""

from __future__ import annotations

import matplotlib.pyplot as plt
import pytest

import planner.figures as figures
from planner.cli import main
from planner.errors import InputError
from planner.problem import load
from planner.rollout import rollout


@pytest.fixture()
def quick(monkeypatch):
    """make_figures with tiny figures and no scenes: the folder handling alone."""
    monkeypatch.setattr(figures, "bundled_problems", dict)
    for name in ("fig1_describing_function", "j_versus_distance", "clearance_map",
                 "law_comparison"):
        monkeypatch.setattr(figures, name, lambda: plt.figure(figsize=(1, 1)))


def test_the_output_folder_is_created_with_its_parents(quick, tmp_path):
    paths = figures.make_figures(tmp_path / "a" / "b")
    assert [p.name for p in paths] == ["fig1_describing_function.png", "j_versus_distance.png",
                                       "clearance_map.png", "laws_compared.png"]
    assert all(p.parent == tmp_path / "a" / "b" and p.exists() for p in paths)


def test_the_default_folder_is_figures_in_the_working_directory(quick, tmp_path, monkeypatch,
                                                                 capsys):
    monkeypatch.chdir(tmp_path)  # outside the repository
    assert main(["figures"]) == 0
    assert (tmp_path / "figures" / "j_versus_distance.png").exists()
    assert "wrote figures/" in capsys.readouterr().out


def test_a_file_as_the_output_folder_is_an_error(quick, tmp_path, capsys):
    target = tmp_path / "taken"
    target.write_text("x")
    assert main(["figures", "--out", str(target)]) == 2
    assert "--out: " in capsys.readouterr().err
    with pytest.raises(InputError, match="is a file, not a folder"):
        figures.make_figures(target)


def test_the_fig4_j_jump_is_explained_with_the_links_from_1():
    # J(t) falls 0.48 -> 0.13 around t = 0.6 s while the clearance falls smoothly
    note = figures._j_jump_note(rollout(load("paper-fig4")))
    assert note is not None
    t, value, text = note
    assert 0.55 < t < 0.65 and value > 0.4
    assert "link 3's J comes down from its ceiling J = 2" in text
    assert "undercuts link 2's" in text and "J is not a distance" in text
