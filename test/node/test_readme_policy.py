"""docs/policy.md "Put your policy in front of a robot": its example policy process, taken from
the page as it stands, drives actionground_node over DDS (issue 11, item 7: true on a fresh clone)."""

import numpy as np

from node_harness import ROOT, Harness


def readme_example() -> str:
    text = (ROOT / "docs" / "policy.md").read_text()
    block = text.split("<!-- policy-example:start -->\n")[1].split("\n<!-- policy-example:end -->")[0]
    assert block.startswith("```python\n") and block.endswith("\n```")
    return block[len("```python\n"):-len("\n```")]


def test_the_readme_policy_process_drives_the_node_over_dds():
    code = readme_example()
    assert len(code.splitlines()) <= 45
    namespace = {"__name__": "readme_example"}  # not __main__: the test spins it
    exec(compile(code, "docs/policy.md:policy-example", "exec"), namespace)
    h = Harness(overrides={"action_timeout": 1.0})
    policy = None
    try:
        h.configure_and_activate()
        policy = namespace["MyPolicy"](context=h.ctx)
        h.peer_executor.add_node(policy)
        node = h.node
        c = node.counters
        start = None
        assert h.wait_for(lambda: len(h.commands) > 0)
        start = np.array(h.commands[-1][1][:6])
        # Three chunks of 10 arrived, were placed on their observations' timeline and ran.
        assert h.wait_for(lambda: c.received >= 30 and c.executed >= 10, 10.0), c.as_dict()
        assert not c.rejected, c.as_dict()
        assert h.wait_for(lambda: np.max(np.abs(np.array(h.commands[-1][1][:6]) - start)) > 1e-3)
        assert node.status_code() == "ok"
    finally:
        if policy is not None:
            h.peer_executor.remove_node(policy)
            policy.destroy_node()
        h.close()
