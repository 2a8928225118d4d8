"""Execute the example notebooks in ``notebooks/`` with nbclient: a failing cell fails the test,
and the outputs stored in the repository (so that a code host shows the figures) must be the
ones the current code produces.

Each notebook runs in a fresh kernel whose working directory is a temporary folder (so the GIFs
and CSVs they write under ``out/`` do not litter the repository), with Jupyter's inline plots.
Stored and fresh outputs are compared cell by cell: the same kinds of output (text, PNG, GIF),
and the same text, numbers equal to 1e-3 relative (printed numbers are rounded; values below
1e-9 are rounding noise either way). A cell tagged ``volatile`` (timings) is compared by kind
only. After a change to the library, store the new outputs with::

    python tests/test_notebooks.py            # executes every notebook and writes it back

The tests skip, saying why, when nbformat, nbclient or ipykernel are not installed (``pip
install -e .[dev]`` brings them).
"""

from __future__ import annotations

import json
import os
import re
import sys
import tempfile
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
    "06_sweeps.ipynb",
    "07_panda.ipynb",
    "08_panda_crossing.ipynb",
    "09_panda_orientation.ipynb",
]
# s of wall time per cell, against a hung kernel: the suite's wall bound (pyproject.toml). Each
# notebook, one test, also stays within the suite's 30 s of CPU per test (tests/conftest.py;
# the kernel's CPU counted too): 3-10 s each.
CELL_TIMEOUT = 120
KERNEL = "python3"
MAX_BYTES = 1_500_000  # a stored notebook, outputs included: figures at 100 dpi, small GIFs
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def execute(path: Path, workdir: Path):
    """The notebook at ``path`` executed in a fresh kernel in ``workdir`` (nbformat node)."""
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(path, as_version=4)
    env_backend = os.environ.pop("MPLBACKEND", None)  # the kernel then picks the inline one
    try:
        NotebookClient(nb, timeout=CELL_TIMEOUT, kernel_name=KERNEL,
                       resources={"metadata": {"path": str(workdir)}}).execute()
    finally:
        if env_backend is not None:
            os.environ["MPLBACKEND"] = env_backend
    return nb


def _kinds_and_text(cell) -> tuple[list[str], str]:
    """The output kinds of a code cell (mime types, "stream", "error") and its text."""
    kinds, text = [], []
    for out in cell.get("outputs", []):
        if out["output_type"] == "stream":  # split into messages by timing: coalesced
            kind = f"stream:{out.get('name', 'stdout')}"
            if not kinds or kinds[-1] != kind:
                kinds.append(kind)
            text.append("".join(out["text"]))
        elif out["output_type"] == "error":
            kinds.append("error")
        else:
            data = out.get("data", {})
            kinds += sorted(k for k in data if k != "text/plain")
            if not any(k.startswith("image/") for k in data) and "text/plain" in data:
                text.append("".join(data["text/plain"]))
    return kinds, "".join(text)


def same_text(a: str, b: str) -> bool:
    """Equal words, and numbers equal to 1e-3 relative (both below 1e-9: noise, equal)."""
    if _NUMBER.sub("#", a) != _NUMBER.sub("#", b):
        return False
    for x, y in zip(_NUMBER.findall(a), _NUMBER.findall(b), strict=True):
        u, v = float(x), float(y)
        if not (abs(u - v) <= 1e-3 * max(abs(u), abs(v)) or max(abs(u), abs(v)) < 1e-9):
            return False
    return True


def differences(stored, fresh) -> list[str]:
    """Where the stored outputs are not the fresh ones (cell numbers from 0)."""
    out = []
    cells = [(i, s, f) for i, (s, f) in enumerate(zip(stored.cells, fresh.cells, strict=True))
             if s.cell_type == "code"]
    for i, s, f in cells:
        (sk, st), (fk, ft) = _kinds_and_text(s), _kinds_and_text(f)
        if sk != fk:
            out.append(f"cell {i}: stored outputs {sk}, fresh {fk}")
        elif "volatile" not in s.get("metadata", {}).get("tags", []) and not same_text(st, ft):
            out.append(f"cell {i}: stored text differs from the fresh one:\n--- stored\n{st}"
                       f"\n--- fresh\n{ft}")
    return out


def _imports_or_skip() -> None:
    try:
        import ipykernel  # noqa: F401  (the kernel the notebooks run in)
        import nbclient  # noqa: F401
        import nbformat  # noqa: F401
    except ImportError as exc:
        pytest.skip(f"executing notebooks needs nbformat, nbclient and ipykernel "
                    f"(pip install -e .[dev]): {exc}")


def test_every_notebook_is_listed():
    assert sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")) == sorted(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_notebook_is_stored_with_outputs_and_a_reasonable_size(name):
    nb = json.loads((NOTEBOOKS / name).read_text(encoding="utf-8"))
    outputs = [o for c in nb["cells"] if c["cell_type"] == "code" for o in c.get("outputs", [])]
    assert any(k.startswith("image/") for o in outputs for k in o.get("data", {})), \
        f"{name}: no figure stored; run python tests/test_notebooks.py"
    assert not any(o.get("output_type") == "error" for o in outputs)
    size = (NOTEBOOKS / name).stat().st_size
    assert size < MAX_BYTES, f"{name}: {size / 1e6:.1f} MB stored"


@pytest.mark.parametrize("name", NAMES)
def test_notebook_runs_and_its_stored_outputs_are_the_current_codes(name, tmp_path):
    _imports_or_skip()
    import nbformat
    from jupyter_client.kernelspec import NoSuchKernel

    start = time.perf_counter()
    try:
        fresh = execute(NOTEBOOKS / name, tmp_path)
    except NoSuchKernel:
        pytest.skip(f"no Jupyter kernel named {KERNEL!r} (python -m ipykernel install --user "
                    f"--name {KERNEL})")
    print(f"{name}: executed in {time.perf_counter() - start:.1f} s")
    errors = [o for cell in fresh.cells if cell.cell_type == "code"
              for o in cell.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors, f"{name}: {errors[0]['ename']}: {errors[0]['evalue']}"
    stale = differences(nbformat.read(NOTEBOOKS / name, as_version=4), fresh)
    assert not stale, (f"{name}: the stored outputs are not the current code's (store them "
                       "again: python tests/test_notebooks.py)\n" + "\n".join(stale))


def test_text_comparison_tolerates_rounding_not_changes():
    assert same_text("J = 0.4815 at t = 0.59 s", "J = 0.4816 at t = 0.59 s")
    assert same_text("drift 1.2e-13 mm", "drift 3.4e-14 mm")
    assert not same_text("J = 0.4815", "J = 0.4915")
    assert not same_text("collided True", "collided False")


def store(names: list[str]) -> None:
    """Execute each notebook and write it back with its outputs (the command in the module
    docstring)."""
    import nbformat

    for name in names:
        start = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            nb = execute(NOTEBOOKS / name, Path(tmp))
        for cell in nb.cells:  # no machine-specific metadata in the repository
            cell.get("metadata", {}).pop("execution", None)
        nbformat.write(nb, NOTEBOOKS / name)
        size = (NOTEBOOKS / name).stat().st_size
        print(f"{name}: {time.perf_counter() - start:.1f} s, {size / 1e3:.0f} kB stored")


if __name__ == "__main__":
    store(sys.argv[1:] or NAMES)
