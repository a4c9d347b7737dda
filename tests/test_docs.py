"""The documentation stays inside the repository and stays the front door: the README is short,
no file cites a path outside the clone, and every relative link of the README and of docs/
points at a file (and a heading) that exists."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README_MAX_LINES = 250


def tracked_text_files() -> list[Path]:
    out = subprocess.run(
        ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=False
    ).stdout.split()
    if not out:  # not a git checkout (an sdist): every text file under the root
        out = [str(p.relative_to(ROOT)) for p in ROOT.rglob("*") if p.is_file()]
    exts = {".py", ".md", ".toml", ".txt", ".ipynb", ".json", ".yaml", ".yml", ".cfg"}
    return [
        ROOT / p
        for p in out
        if (Path(p).suffix in exts or Path(p).name in {"Makefile", "run"})
        and ".venv" not in p
        and (ROOT / p).is_file()
    ]


def test_the_readme_is_a_front_door():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines"
    text = "\n".join(lines)
    for must in ("make demo", "make test", "import dcsjax", "python -m experiments.avoidance"):
        assert must in text, must


# a path outside the clone, or the design notes by their old name
# (written with character classes, so that this file does not match its own pattern)
OUTSIDE = re.compile(r"[.][.]/sha[r]ed|DESIG[N] §|DESIG[N][.]md")


def test_nothing_cites_a_path_outside_the_repository():
    hits = []
    for path in tracked_text_files():
        if path.name == "test_docs.py":
            continue
        for i, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if OUTSIDE.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{i}: {line.strip()[:80]}")
    assert not hits, "\n".join(hits)


def anchors(md: str) -> set[str]:
    """GitHub's heading anchors of a Markdown text."""
    out = set()
    for line in md.splitlines():
        m = re.match(r"^#{1,6}\s+(.*)", line)
        if m:
            h = m.group(1).strip().lower()
            h = re.sub(r"[^\w\- ]", "", h)
            out.add(h.replace(" ", "-"))
    return out


PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\]\(([^)\s]+)\)|^\[[^\]]+\]:\s*(\S+)", re.M)


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_every_relative_link_resolves(page):
    text = page.read_text()
    bad = []
    for m in LINK.finditer(text):
        target = m.group(1) or m.group(2)
        if re.match(r"[a-z]+:", target):  # http:, https:, mailto:
            continue
        path, _, frag = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            bad.append(target)
        elif frag and dest.suffix == ".md" and frag not in anchors(dest.read_text()):
            bad.append(target)
    assert not bad, f"{page.relative_to(ROOT)}: broken links {bad}"


def test_the_design_document_keeps_its_numbered_sections():
    """Code comments cite ``docs/design.md §N``: every cited section exists."""
    heads = {
        int(m.group(1))
        for m in re.finditer(r"^## (\d+)\.", (ROOT / "docs/design.md").read_text(), re.M)
    }
    cited = set()
    for path in tracked_text_files():
        for m in re.finditer(r"design\.md §(\d+)", path.read_text(errors="replace")):
            cited.add(int(m.group(1)))
    assert cited and cited <= heads, f"cited {sorted(cited)}, sections {sorted(heads)}"


def test_the_best_settings_numbers_are_its_stored_record():
    """The best setting's table in docs/results.md and its two rows in the README's headline
    table are generated from ``results/best128r/report.json`` (the stored output of
    ``python -m experiments.report runs/best128r --json``): a number typed by hand, or a
    record replaced without the docs, fails here."""
    import json

    from experiments.report import condition_card, pct

    rec = json.loads((ROOT / "results" / "best128r" / "report.json").read_text())
    (row,) = rec["conditions"]
    card = condition_card(
        row, "progress 20, γ 0.97, β_μ 1e-4; 128 fresh seeds × 10,000 trials", "realistic sonar"
    )
    assert card in (ROOT / "docs" / "results.md").read_text()
    readme = (ROOT / "README.md").read_text()
    best = (
        f"| 128 | {pct(row['learned_at_end'])} | **{pct(row['useful_at_end'])}** | "
        f"{row['speed'][1]:.2f} m/s, {row['collisions_per_100m'][1]:.1f} | [results][r-best] |"
    )
    w = row["wanderer"]
    wanderer = f"| {w['speed'][1]:.2f} m/s, {w['collisions_per_100m'][1]:.1f} | [results][r-best] |"
    assert best in readme and wanderer in readme
    # the record names the run it came from
    prov = json.loads((ROOT / "results" / "best128r" / "config.json").read_text())["provenance"]
    assert prov["git_commit"][:7] in (ROOT / "docs" / "results.md").read_text()
    assert row["seeds"] == 128 and row["trials"] == 10_000


def test_the_heldout_preview_numbers_are_its_stored_record():
    """The held-out table of docs/results.md is ``summary_table`` of the stored record."""
    import json

    from experiments.avoidance.rooms import summary_table

    rec = json.loads((ROOT / "results" / "heldout-v1-preview" / "summary.json").read_text())
    assert summary_table(rec["summary"]) in (ROOT / "docs" / "results.md").read_text()
    assert [r["rooms"] for r in rec["summary"]] == [10] * 4 and rec["heldout"] == "heldout-v1"


def test_the_heldout_tight_level_numbers_are_its_stored_record():
    import json

    from experiments.avoidance.rooms import summary_table

    rec = json.loads((ROOT / "results" / "heldout-v1-gap1.1" / "summary.json").read_text())
    assert summary_table(rec["summary"]) in (ROOT / "docs" / "results.md").read_text()
    assert rec["summary"][0]["rooms"] == 100 and rec["summary"][0]["seeds"] == 128


def test_the_family_runs_numbers_are_its_stored_record():
    """The test-world table of the run trained across the family is ``condition_card`` of
    ``results/rooms128/report.json``, and the section names the run's commit."""
    import json

    from experiments.report import condition_card

    rec = json.loads((ROOT / "results" / "rooms128" / "report.json").read_text())
    (row,) = rec["conditions"]
    card = condition_card(
        row, "trained across 256 rooms of train-v1; 128 seeds × 10,000 trials", "realistic sonar"
    )
    text = (ROOT / "docs" / "results.md").read_text()
    assert card in text
    prov = json.loads((ROOT / "results" / "rooms128" / "config.json").read_text())["provenance"]
    assert prov["git_commit"][:7] in text and "run.train_family=train-v1" in prov["command"]
    assert row["seeds"] == 128 and row["trials"] == 10_000


def test_the_training_across_rooms_cost_is_its_stored_benchmark():
    import json

    b = json.loads((ROOT / "results" / "bench-train-rooms" / "bench.json").read_text())["ab"][0]
    line = (
        f"The stack trains at {b['agent_steps_per_s_b'] / 1e3:,.0f}k agent-steps/s against "
        f"{b['agent_steps_per_s_a'] / 1e3:,.0f}k: ×{b['speedup_b_over_a']:.2f} the speed, "
        f"{100 * (1 / b['speedup_b_over_a'] - 1):.0f} % more time per step"
    )
    assert line in (ROOT / "docs" / "performance.md").read_text()
    assert (
        b["seeds"] == 1024
        and "--train-rooms 256"
        in json.loads((ROOT / "results" / "bench-train-rooms" / "bench.json").read_text())[
            "machine"
        ]["command"]
    )


def test_the_family_runs_heldout_tables_are_its_stored_records():
    import json

    from experiments.report import heldout_markdown
    from experiments.report.formatting import heldout_versus_markdown

    rec = json.loads((ROOT / "results" / "rooms128" / "report.json").read_text())
    vs = json.loads((ROOT / "results" / "rooms128" / "versus-best128r.json").read_text())
    text = (ROOT / "docs" / "results.md").read_text()
    assert heldout_markdown(rec["heldout"]) in text
    assert heldout_versus_markdown(vs["heldout_versus"]) in text
    assert [r["rooms"] for r in rec["heldout"]] == [100] * 4
    assert [r["min_gap"] for r in rec["heldout"]] == [1.1, 1.3, 1.5, 2.0]


def test_the_docs_generated_tables_equal_the_archive():
    """Every block between ``<!-- generated: KEY -->`` and ``<!-- /generated -->`` in the README,
    docs/ and results/README.md is its archive record rendered again (``make tables``), and
    every table of ``results/tables.json`` is shown somewhere."""
    from experiments.report.archive import check, doc_files

    assert check(ROOT) == []
    keys = "\n".join(p.read_text() for p in doc_files(ROOT))
    for key in ("best128r", "rooms128/heldout", "heldout-v1-gap1.1", "ledger"):
        assert f"<!-- generated: {key} -->" in keys


def test_a_number_changed_by_hand_in_a_generated_table_fails_the_check(tmp_path, capsys):
    """A copy of the repository's docs and archive with one digit of a generated table changed:
    the check names the file and the block, exits 1, and ``--write`` puts the record back."""
    import re
    import shutil

    from experiments.report import archive as AR

    for d in ("docs", "results"):
        shutil.copytree(ROOT / d, tmp_path / d)
    shutil.copy(ROOT / "README.md", tmp_path / "README.md")
    page = tmp_path / "docs" / "results.md"
    text = page.read_text()
    start = text.index("<!-- generated: rooms128 -->")
    m = re.compile(r"\*\*(\d+) %").search(text, start)  # the bold headline: useful at the end
    changed = text[: m.start(1)] + str(int(m.group(1)) + 1) + text[m.end(1) :]
    page.write_text(changed)
    assert AR.main(["--root", str(tmp_path)]) == 1
    assert "differs from the archive: docs/results.md: rooms128" in capsys.readouterr().out
    assert AR.main(["--root", str(tmp_path), "--write"]) == 0
    assert page.read_text() == text
    assert AR.main(["--root", str(tmp_path)]) == 0
