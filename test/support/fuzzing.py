"""Budget of the property-based fuzz tests (``test_fuzz_adapters.py``, ``test_fuzz_codec.py``).

CI form (the default): a fixed number of examples per property, derandomized and without the
example database, so every run tries the same inputs and the two files finish in seconds.

Long form, by hand: ``AG_FUZZ_EXAMPLES=20000 scripts/test test/adapters/test_fuzz_adapters.py
test/core/test_fuzz_codec.py`` gives every property that many examples with fresh random seeds, and
hypothesis' database (``.hypothesis/``, git-ignored) keeps any failure for the next run. A
failure found that way belongs in the regression corpus: an ``@example(...)`` on the property.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings, strategies as st

#: Examples per property of the long form (unset or 0: the CI form).
LONG_EXAMPLES = int(os.environ.get("AG_FUZZ_EXAMPLES", "0") or 0)

_QUIET = [HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large]


def fuzz(ci_examples: int) -> settings:
    """Settings of one property: ``ci_examples`` derandomized examples, or the long form's count."""
    if LONG_EXAMPLES > 0:
        return settings(max_examples=LONG_EXAMPLES, deadline=None, derandomize=False,
                        suppress_health_check=_QUIET, print_blob=True)
    return settings(max_examples=ci_examples, deadline=None, derandomize=True, database=None,
                    suppress_health_check=_QUIET, print_blob=True)


@st.composite
def weighted(draw, *choices):
    """``one_of`` with weights: ``weighted((3, a), (1, b))`` draws from ``a`` 3 times in 4.
    (Repeating a strategy in ``one_of`` does not weight it.)"""
    k = draw(st.integers(0, sum(w for w, _ in choices) - 1))
    for w, strategy in choices:
        if k < w:
            return draw(strategy)
        k -= w
    raise AssertionError("unreachable")
