"""The summary table of `dsr reproduce` and the README's results block: rendered from the json only, replaced
between its markers, and the README's block equal to what docs/results.json renders (no hand-edited table)."""
import json
from pathlib import Path

import pytest
import yaml

from dsr.paths import config_dir
from dsr.reproduce import (BUDGETS, README_MARKERS, TASK_ORDER, read_readme_block, readme_block, render_markdown,
                           render_summary, write_readme_block)

REPO = Path(__file__).resolve().parents[1]


def _paper():
    return yaml.safe_load(config_dir("paper", "results.yaml").read_text())


def _cell(sr, episodes=200):
    return {"sr": sr, "episodes": episodes, "distinct_references": 150, "checkpoint": ""}


def _res(source="assets"):
    meta = {"command": "dsr reproduce --assets --budget readme --readme README.md", "mode": source,
            "profile": "cpu", "budget": "readme", "budget_values": dict(BUDGETS["readme"]), "runs": "runs",
            "out": "docs/results.md", "readme": "README.md", "git_commit": "abc123", "date": "d", "wall_s": 1.0,
            "tasks": list(TASK_ORDER)}
    if source == "assets":
        meta["assets"] = {"root": "python/dsr/assets", "prior": "prior_mmfp.pt", "prior_sha256": "0" * 64,
                          "shipped": {}, "banks": {}, "bank_seed": 1, "bank_size": 200, "randomization": "off"}
    return {"meta": meta,
            "summary": {"source": source, "tasks": {
                "bowl": {"kinematic_retargeting": _cell(0.015), "teacher": _cell(0.8125), "student": _cell(0.6)},
                "hammer": {"kinematic_retargeting": _cell(0.0), "teacher": _cell(0.405), "student": None}}},
            "table1_left": {}, "jerk": {}, "table1_right": {}, "table2": [], "table3": {"teacher": {}, "student": {}},
            "notes": ["Summary and Table 3: no shipped student for hammer (its cells are '-')."], "commands": [],
            "trained": [], "plots": []}


def _rows(lines):
    return {c[0]: c for c in ([x.strip() for x in line.strip("|").split("|")] for line in lines[2:])}


def test_readme_budget_is_200_episodes_per_cell():
    b = BUDGETS["readme"]
    assert (b["num_envs"], b["trials"], b["seeds"]) == (100, 2, 1)
    from dsr.cli import build_parser

    assert build_parser().parse_args(["reproduce", "--budget", "readme"]).budget == "readme"


def test_summary_has_a_row_per_task_in_the_paper_order_with_the_paper_numbers():
    lines = render_summary(_res(), _paper())
    assert lines[0].startswith("| task | ours: kinematic retargeting SR (%) | ours: shipped teacher SR (%) | ours: "
                               "shipped student SR (%) | paper: task-space residual SR (%) | paper: kinematic")
    rows = _rows(lines)
    assert list(rows) == list(TASK_ORDER)
    assert rows["bowl"] == ["bowl", "1.5", "81.2", "60.0", "94.8", "2.2", "200"]
    assert rows["hammer"] == ["hammer", "0.0", "40.5", "-", "60.3", "0.0", "200"]
    assert rows["book"] == ["book", "-", "-", "-", "61.6", "0.0", "-"]
    # the run-folder source names its columns without "shipped"
    assert "| ours: teacher SR (%) | ours: student SR (%) |" in render_summary(_res("runs"), _paper())[0]
    md = render_markdown(_res(), _paper(), REPO / "docs")
    assert md.index("## Summary") < md.index("## Table 1 (left)")
    assert "\n".join(lines) in md and "no shipped student for hammer" in md


def test_readme_block_is_replaced_between_the_markers_only(tmp_path):
    begin, end = README_MARKERS
    path = tmp_path / "README.md"
    path.write_text(f"# t\n\n## Results\n\nprose\n\n{begin}\n(run the command above)\n{end}\n\nafter\n")
    block = readme_block(_res(), _paper())
    assert block.splitlines()[0].startswith("Success rate per task from `dsr reproduce --assets --budget readme "
                                            "--readme README.md` at commit `abc123`")
    assert "[docs/results.md](docs/results.md)" in block.splitlines()[0]
    write_readme_block(path, block)
    text = path.read_text()
    assert text == f"# t\n\n## Results\n\nprose\n\n{begin}\n{block.strip()}\n{end}\n\nafter\n"
    assert read_readme_block(path) == block.strip("\n")
    write_readme_block(path, block)  # idempotent
    assert path.read_text() == text
    for broken in (f"{begin}\nno end\n", f"no begin\n{end}\n", f"{end}\n{begin}\n", f"{begin}\n{end}\n{begin}\n{end}\n",
                   "nothing\n"):
        path.write_text(broken)
        with pytest.raises(ValueError, match=r"README\.md: no results block: expected the marker lines "
                                             r"<!-- results:begin --> and <!-- results:end -->"):
            write_readme_block(path, block)
        assert path.read_text() == broken


def test_readme_results_block_is_the_one_docs_results_json_renders():
    """README.md's results block is generated (`dsr reproduce ... --readme README.md`), not typed: it must equal
    the block rendered from docs/results.json."""
    begin, end = README_MARKERS
    readme = REPO / "README.md"
    text = readme.read_text()
    results = text.split("\n## Results\n", 1)[1].split("\n## ", 1)[0]
    assert begin in results and end in results, "README.md: the results block belongs in its '## Results' section"
    res = json.loads((REPO / "docs" / "results.json").read_text())
    if not res.get("summary"):
        pytest.skip("docs/results.json has no summary table yet: regenerate it with `dsr reproduce --assets "
                    "--budget readme --readme README.md`")
    assert read_readme_block(readme) == readme_block(res, _paper()).strip("\n"), (
        "README.md's results block differs from the one docs/results.json renders: do not edit it by hand; rerun "
        f"`{res['meta']['command']}`")
