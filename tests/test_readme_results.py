"""README.md quotes docs/results/ and nothing else: every generated block is its results file
byte for byte, every results file is what its JSON renders to, and every table is stamped
with the commit and the versions of requirements.lock (`make results`, benchmarks/results.py).
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))
import results  # noqa: E402  (benchmarks/results.py)

#: the tables the README must quote (its results, its speed section, the lock's versions)
README_TABLES = {"versions", "reproduce", "accuracy", "balloons_0.5kg", "balloons_traction", "clinic",
                 "sobol", "speed_induction", "speed_realtime", "speed_sweep", "speed_render"}


def stale_blocks(text: str, results_dir: Path) -> list[str]:
    """What is wrong with a document's blocks: a missing source, or a block not its source."""
    wrong = []
    for name, content in results.blocks(text):
        source = results_dir / f"{name}.md"
        if not source.exists():
            wrong.append(f"{name}: no {source.name}")
        elif content != source.read_text(encoding="utf-8"):
            wrong.append(f"{name}: differs from {source.name} (run make results, or results.py --render)")
    return wrong


def unrendered(results_dir: Path) -> list[str]:
    """The results files that are not what their JSON renders to (a number edited by hand)."""
    wrong = []
    for path in sorted(results_dir.glob("*.json")):
        md = path.with_suffix(".md")
        table = json.loads(path.read_text(encoding="utf-8"))
        if not md.exists() or md.read_text(encoding="utf-8") != results.markdown(table):
            wrong.append(md.name)
    return wrong


@pytest.mark.parametrize("document", [p.relative_to(ROOT).as_posix() for p in results.documents()])
def test_every_generated_block_is_its_results_file(document):
    text = (ROOT / document).read_text(encoding="utf-8")
    assert text.count("<!-- results:") == len(results.blocks(text)) == text.count("<!-- /results -->"), \
        f"{document}: an unclosed or malformed generated block"
    assert stale_blocks(text, results.OUT) == []


def test_the_readme_quotes_every_table_and_each_exists():
    quoted = {name for name, _ in results.blocks((ROOT / "README.md").read_text(encoding="utf-8"))}
    assert README_TABLES <= quoted, f"README.md lacks the blocks {sorted(README_TABLES - quoted)}"
    for name in quoted:
        assert (results.OUT / f"{name}.json").exists(), f"docs/results/{name}.json"


def test_every_results_file_is_rendered_from_its_json():
    assert sorted(results.OUT.glob("*.json")), "docs/results/ is empty: run make results"
    assert unrendered(results.OUT) == []
    assert {p.stem for p in results.OUT.glob("*.md")} == {p.stem for p in results.OUT.glob("*.json")}


def test_every_table_is_stamped_with_the_commit_and_the_locks_versions():
    pins = results.lock_pins()
    for path in sorted(results.OUT.glob("*.json")):
        stamp = json.loads(path.read_text())["stamp"]
        assert re.fullmatch(r"[0-9a-f]{40}", stamp["commit"]), path.name
        assert isinstance(stamp["dirty"], bool), path.name
        versions = stamp["versions"]
        assert {"Python", "mujoco", "numpy", "scipy"} <= set(versions), path.name
        for name, version in versions.items():
            if name != "Python":
                pin = pins[results.normalise(name)]
                assert pin == version, f"{path.name} was measured with {name} {version}, the lock has {pin}"
    (listed,) = json.loads((results.OUT / "versions.json").read_text())["rows"]
    assert {"Python", "mujoco", "numpy", "scipy"} <= set(listed)
    for name, version in listed.items():
        if name != "Python":
            assert pins[results.normalise(name)] == version, f"versions.md: {name} {version}"


def test_a_number_edited_by_hand_is_caught(tmp_path):
    """The checks can fail: one digit changed in a README block, or in a results file and its
    block together, is found."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    name, content = next((n, c) for n, c in results.blocks(readme) if n == "balloons_0.5kg")
    digit = re.search(r"\| (\d)\.\d", content)
    edited = content[:digit.start(1)] + str((int(digit.group(1)) + 1) % 10) + content[digit.end(1):]
    assert stale_blocks(readme.replace(content, edited), results.OUT) == [
        f"{name}: differs from {name}.md (run make results, or results.py --render)"]
    for path in results.OUT.iterdir():
        (tmp_path / path.name).write_bytes(path.read_bytes())
    (tmp_path / f"{name}.md").write_text(edited, encoding="utf-8")
    assert stale_blocks(readme.replace(content, edited), tmp_path) == []
    assert unrendered(tmp_path) == [f"{name}.md"]


def test_update_blocks_writes_the_source_between_the_markers():
    text = "a\n<!-- results:x -->\nold 1.23\n<!-- /results -->\nb\n<!-- results:y -->\n<!-- /results -->\n"
    new = results.update_blocks(text, lambda name: f"| {name} | 4.56 |\n")
    assert new == ("a\n<!-- results:x -->\n| x | 4.56 |\n<!-- /results -->\nb\n"
                   "<!-- results:y -->\n| y | 4.56 |\n<!-- /results -->\n")
    assert results.blocks(new) == [("x", "| x | 4.56 |\n"), ("y", "| y | 4.56 |\n")]


def test_no_measurement_diary_outside_the_generated_blocks():
    """Dated or re-measured figures belong in docs/results/, not in the README's prose."""
    prose = results.BLOCK.sub("", (ROOT / "README.md").read_text(encoding="utf-8"))
    assert re.findall(r"\b20\d\d-\d\d-\d\d\b", prose) == []
    assert re.findall(r"(?i)re-measured|measured on this", prose) == []


def test_the_ranges_docs_failures_md_quotes_are_the_codes():
    """docs/failures.md gave 1e-3 as sample_interval_s's minimum where the code has 1e-4:
    every "`name` >= x" and "`name` in [a, b]" it quotes is the parameter's own bound."""
    import re

    from cervixmj.params import PARAMS

    text = (ROOT / "docs" / "failures.md").read_text()
    quoted = re.findall(r"`(\w+)` ≥ ([0-9]+(?:\.[0-9]+)?(?:e[+-]?[0-9]+)?)", text)
    assert len(quoted) >= 5
    for name, lo in quoted:
        assert PARAMS[name].bounds.lo == float(lo), name
    for name, lo, hi in re.findall(r"`(\w+)` in \[([0-9.e+-]+), ([0-9.e+-]+)\]", text):
        assert (PARAMS[name].bounds.lo, PARAMS[name].bounds.hi) == (float(lo), float(hi)), name


def test_the_readme_says_what_a_schedule_runs_desired_rate_holds(tmp_path):
    """The README said the schedule law's desired_rate_cm_per_h was empty; it is nan."""
    from cervixmj.cli import main

    assert main(["simulate", "--set", "tissue_law=schedule", "--set", "max_time_h=0.1",
                 "--out", str(tmp_path / "o")]) == 0
    lines = [row for row in (tmp_path / "o" / "trajectory.csv").read_text().splitlines()
             if not row.startswith("#")]
    column = lines[0].split(",").index("desired_rate_cm_per_h")
    assert {row.split(",")[column] for row in lines[1:]} == {"nan"}
    assert "`nan` in every row under the `schedule`" in " ".join((ROOT / "README.md").read_text().split())


def test_every_test_docs_failures_md_names_exists():
    """docs/failures.md lists each guard with its test: each named test is in its file."""
    import re

    text = (ROOT / "docs" / "failures.md").read_text()
    named = 0
    for path, rest in re.findall(r"`(tests/test_\w+\.py)((?:::\w+)?)`", text):
        assert (ROOT / path).exists(), path
        if rest:
            assert f"def {rest[2:]}(" in (ROOT / path).read_text(), path + rest
            named += 1
    last = None  # "`::name`" continues the file named before it
    for token in re.findall(r"`(tests/test_\w+\.py)(?:::\w+)?`|`::(\w+)`", text):
        file, name = token
        if file:
            last = file
        elif last is not None:
            assert f"def {name}(" in (ROOT / last).read_text(), f"{last}::{name}"
            named += 1
    assert named >= 30
