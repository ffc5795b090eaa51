"""A seeded sample of benchmarks/fuzz_replay.py's hostile step logs (the campaign runs 10^4).

Each input (bytes, lines or fields of a real log changed, raw tokens no JSON encoder
writes, garbage files, special files as the log or in its header) must end, under a 5 s
alarm, in a ``LogIntegrityError``, a located ``SpecError``, another ``CcmcError`` or a
replay report, with no control character, no line of /etc/passwd and no content of a file
the log's writer did not know in any message.
"""

from __future__ import annotations

import importlib.util
import sys

import pytest
from shipped import ROOT

pytestmark = pytest.mark.slow
SAMPLE = 1000


def _campaign_module():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("fuzz_replay", ROOT / "benchmarks" / "fuzz_replay.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["fuzz_replay"] = module  # (its dataclasses look their module up)
    spec.loader.exec_module(module)
    return module


def test_a_seeded_sample_of_hostile_logs_ends_in_located_errors_or_reports() -> None:
    fuzz = _campaign_module()
    results = fuzz.campaign(SAMPLE, seed=20240611)
    assert not results.failures, "\n".join(results.failures[:10])
    assert results.count == SAMPLE and set(results.outcomes) == set(fuzz.KINDS)
    seen = {outcome for counts in results.outcomes.values() for outcome in counts}
    assert {"integrity error", "located error", "replayed: different"} <= seen, seen
    assert results.slowest[0] < fuzz.ALARM_S, results.slowest
