"""The notebooks run end to end on a small configuration (they generate their own small results
with the project's commands), so they cannot silently break. The committed copies hold the
outputs of the full-size results."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NB_DIR = Path(__file__).resolve().parents[1] / "notebooks"
# what each notebook must print when it works (a computed result, not just a heading)
EXPECT = {
    "seed_variance.ipynb": ["learned at end", "difference realistic - ideal", "Welch", "disjoint"],
    "lr_sweep.ipynb": ["p Holm", "best on the tuning seeds", "fresh seeds, best"],
    "rules.ipynb": ["rules. IF the eight sonar readings", "rules, mean sigma_v"],
    "prior_knowledge.ipynb": ["training collisions: whole run", "improves on the prior"],
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(EXPECT))
def test_notebook_runs_on_a_small_configuration(name, tmp_path, monkeypatch):
    monkeypatch.setenv("DCSJAX_NB_SMALL", "1")
    monkeypatch.setenv("DCSJAX_NB_OUT", str(tmp_path))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(NB_DIR / name, as_version=4)
    NotebookClient(
        nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(NB_DIR)}}
    ).execute()
    text = "\n".join(
        o.get("text", "") + str(o.get("data", {}).get("text/plain", ""))
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.get("outputs", [])
    )
    errors = [o for c in nb.cells for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
    for s in EXPECT[name]:
        assert s in text, f"{name}: {s!r} not in the outputs"


def test_committed_notebooks_hold_their_outputs():
    for name in EXPECT:
        nb = nbformat.read(NB_DIR / name, as_version=4)
        code = [c for c in nb.cells if c.cell_type == "code"]
        assert code and all(c.get("outputs") for c in code[1:]), f"{name} lacks outputs"
        assert not any(
            o.get("output_type") == "error" for c in code for o in c.get("outputs", [])
        ), name
