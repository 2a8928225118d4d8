"""Execute the example notebooks in ``notebooks/`` with nbclient: a failing cell fails the test.

Each notebook runs in a fresh kernel whose working directory is a temporary folder (so the GIFs
and CSVs they write under ``out/`` do not litter the repository), with ``MPLBACKEND=Agg``. The
tests skip, saying why, when nbformat, nbclient or ipykernel are not installed (``pip install -e
.[dev]`` brings them). A second, kernel-free check makes sure the notebooks are stored without
outputs.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
NAMES = [
    "01_describing_function.ipynb",
    "02_obstacle_avoidance_fig3.ipynb",
    "03_rectangular_obstacle_fig4.ipynb",
    "04_your_own_problem.ipynb",
    "05_avoidance_laws.ipynb",
]
CELL_TIMEOUT = 120  # s per cell; each notebook takes well under a minute on two cores
KERNEL = "python3"


def test_every_notebook_is_listed():
    assert sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")) == sorted(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_notebook_is_stored_without_outputs(name):
    nb = json.loads((NOTEBOOKS / name).read_text(encoding="utf-8"))
    dirty = [i for i, cell in enumerate(nb["cells"]) if cell["cell_type"] == "code"
             and (cell.get("outputs") or cell.get("execution_count") is not None)]
    assert not dirty, f"{name}: cells {dirty} have stored outputs (clear them before committing)"


@pytest.mark.parametrize("name", NAMES)
def test_notebook_executes(name, tmp_path, monkeypatch):
    try:
        import ipykernel  # noqa: F401  (the kernel the notebooks run in)
        import nbformat
        from jupyter_client.kernelspec import NoSuchKernel
        from nbclient import NotebookClient
    except ImportError as exc:
        pytest.skip(f"executing notebooks needs nbformat, nbclient and ipykernel "
                    f"(pip install -e .[dev]): {exc}")

    monkeypatch.setenv("MPLBACKEND", "Agg")  # the kernel inherits the environment
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = NotebookClient(nb, timeout=CELL_TIMEOUT, kernel_name=KERNEL,
                            resources={"metadata": {"path": str(tmp_path)}})
    start = time.perf_counter()
    try:
        client.execute()
    except NoSuchKernel:
        pytest.skip(f"no Jupyter kernel named {KERNEL!r} (python -m ipykernel install --user "
                    f"--name {KERNEL})")
    elapsed = time.perf_counter() - start
    print(f"{name}: executed in {elapsed:.1f} s")
    errors = [o for cell in nb.cells if cell.cell_type == "code"
              for o in cell.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors, f"{name}: {errors[0]['ename']}: {errors[0]['evalue']}"
