"""The core demo (README's main command until the sim demo exists) runs end to end."""

import re

from actionground_ros import demo


def test_demo_prints_per_step_diagnostics_and_a_table_for_every_mode(capsys):
    assert demo.main(["--robot", "piper", "--noise", "0.0", "--every", "10", "--max-steps", "150"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"actionground_el\s+step\s+0\s+approach\s+\|r_EL\|\s+\d", out)
    rows = {m.group(1): m.group(2) for m in re.finditer(
        r"^(baseline|temporal|actionground|actionground_el)\s+(True|False)\s", out, re.M)}
    assert set(rows) == {"baseline", "temporal", "actionground", "actionground_el"}
    # The clean scripted expert completes the task in every mode.
    assert set(rows.values()) == {"True"}, out


def test_demo_panda(capsys):
    assert demo.main(["--robot", "panda", "--modes", "baseline,actionground", "--every", "0"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^actionground\s+True", out, re.M), out
