"""The notebooks run top to bottom (executed with nbclient, outputs discarded) and show their
figures: every cell that draws one has an image among its outputs (importing hexajax must not
switch the kernel off its inline backend). In git they carry no outputs: their numbers come
from JAX and would change with every jax release and machine, so stored outputs could only be
checked by re-running them (scripts/run_notebooks.sh writes executed copies into runs/)."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_is_stored_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    code = [cell for cell in nb.cells if cell.cell_type == "code"]
    assert not any(cell.get("outputs") or cell.get("execution_count") for cell in code), (
        f"{path.name} holds outputs: clear them (jupyter nbconvert --clear-output --inplace)"
    )


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_executes(path, monkeypatch):
    nb = nbformat.read(path, as_version=4)
    monkeypatch.setenv("SMOKE_TEST", "1")  # the kernel's: each notebook's smaller budgets
    # The timeout guards against a hung kernel; it is not a performance check.
    NotebookClient(
        nb, timeout=1800, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    ).execute()
    cells = [cell for cell in nb.cells if cell.cell_type == "code"]
    outputs = [o for cell in cells for o in cell.get("outputs", [])]
    assert not any(o.get("output_type") == "error" for o in outputs)
    plotting = [c for c in cells if "plt.show()" in c.source]
    assert plotting, "each notebook shows at least one figure"
    for cell in plotting:
        images = [o for o in cell.get("outputs", []) if "image/png" in o.get("data", {})]
        assert images, f"no figure in the output of: {cell.source[:80]!r}"
