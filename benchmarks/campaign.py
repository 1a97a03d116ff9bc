"""The reliability campaign's table: its rows, their Markdown, the gates that failed.

Every section of the campaign (``benchmarks/reliability.py``'s own, ``reliability_piper``,
``reliability_process``) is a ``run(table, full)`` that adds its figures to one
:class:`CampaignTable`; ``scripts/reliability`` prints the table and exits 1 when a gating
figure is not met. This module imports no section, so the sections import nothing of each
other (no import cycle).
"""

from __future__ import annotations

from typing import NamedTuple


class Row(NamedTuple):
    """One figure of the campaign."""

    section: str
    what: str
    figure: str
    measured: str
    met: bool
    #: A miss fails the run (safety invariants, injected-clock timings); wall-clock timings on a
    #: shared machine are reported, not gated (a benchmark, not a flaky test).
    gating: bool = True


class CampaignTable:
    """The figures of one run, in the order they were measured.

    Args:
        echo: Print each row as it is added (the campaign's progress).
    """

    def __init__(self, echo: bool = True):
        self.rows: list[Row] = []
        self.echo = echo

    def row(self, section: str, what: str, figure: str, measured: str, met: bool, gating: bool = True) -> None:
        """Add one figure (the signature every section calls as ``row(...)``)."""
        r = Row(section, what, figure, measured, bool(met), gating)
        self.rows.append(r)
        if self.echo:
            print(f"  [{'ok' if r.met else 'NOT MET'}] {what}: {measured} (figure: {figure})", flush=True)

    @property
    def failed_gates(self) -> list[str]:
        """The ``what`` of every gating figure not met."""
        return [r.what for r in self.rows if r.gating and not r.met]

    def markdown(self) -> str:
        """The table as Markdown (docs/reliability.md is this with a header)."""
        lines = ["| section | what | figure | measured | met |", "|---|---|---|---|---|"]
        lines += [f"| {r.section} | {r.what} | {r.figure} | {r.measured}{'' if r.gating else ' (reported)'} | "
                  f"{'yes' if r.met else '**no**'} |" for r in self.rows]
        return "\n".join(lines)
