"""The reliability campaign's table (benchmarks/campaign.py) and its driver: one table every
section's ``run(table, full)`` adds to, printed as Markdown, exit 1 when a gating figure is not met
(CI runs scripts/reliability for that)."""

import sys
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"
if str(BENCHMARKS) not in sys.path:
    sys.path.insert(0, str(BENCHMARKS))

from campaign import CampaignTable, Row  # noqa: E402


def test_rows_markdown_and_failed_gates():
    t = CampaignTable(echo=False)
    t.row("clock", "hold", "<= 20 ms", "15.0 ms", True)
    t.row("dds", "halt", "<= 110 ms", "130 ms", False, gating=False)  # reported, not gated
    t.row("soak", "violations", "0", "2", False)
    assert t.rows[1] == Row("dds", "halt", "<= 110 ms", "130 ms", False, False)
    assert t.failed_gates == ["violations"]
    assert t.markdown().splitlines() == [
        "| section | what | figure | measured | met |", "|---|---|---|---|---|",
        "| clock | hold | <= 20 ms | 15.0 ms | yes |",
        "| dds | halt | <= 110 ms | 130 ms (reported) | **no** |",
        "| soak | violations | 0 | 2 | **no** |"]


def test_the_campaign_exits_1_exactly_when_a_gate_fails(monkeypatch, capsys, tmp_path):
    import reliability

    assert reliability.SECTIONS[0] is reliability.run and len(reliability.SECTIONS) == 3
    seen = []

    def fine(table, full):
        seen.append(full)
        table.row("x", "a", "f", "m", True)
        table.row("x", "b", "f", "m", False, gating=False)

    def broken(table, full):
        table.row("y", "c", "f", "m", False)

    monkeypatch.setattr(reliability, "SECTIONS", (fine,))
    assert reliability.main(["--full", "--write", str(tmp_path / "r.md")]) == 0 and seen == [True]
    assert "| x | b | f | m (reported) | **no** |" in (tmp_path / "r.md").read_text()
    monkeypatch.setattr(reliability, "SECTIONS", (fine, broken))
    assert reliability.main([]) == 1 and seen == [True, False]
    out = capsys.readouterr().out
    assert "NOT MET: c" in out and "| y | c | f | m | **no** |" in out
