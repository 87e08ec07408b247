"""compare_sync_modes: the benchmark's table of path mode against the study's phase-synchronised mode."""
import math

import numpy as np

from gateway.motion.compare import compare_sync_modes, summarize


def test_comparison_rows_are_reproducible_and_consistent():
    rows = compare_sync_modes("weld6", 3, seed=7)
    again = compare_sync_modes("weld6", 3, seed=7)
    assert rows == again and len(rows) == 3
    for r in rows:
        assert 50.0 <= r.length_mm <= 300.0 and 0.0 <= r.rotation_deg <= 30.0 and 10.0 <= r.speed_mm_s <= 250.0
        # the path mode is straight by construction, also after a re-plan from a moving state
        assert r.path_deviation_um < 1e-3 and r.replan_path_deviation_um < 1e-3
        # phase synchronisation, where Ruckig kept it, scales one profile onto all DoFs: straight too
        if not r.phase_fallback:
            assert r.phase_deviation_um < 1e-3
        if not r.replan_phase_fallback:
            assert r.replan_phase_deviation_um < 1e-3
        # the path mode keeps the travel speed, so it cannot be quicker than length / speed
        assert r.path_max_speed_mm_s <= r.speed_mm_s * (1 + 1e-6)
        assert r.path_duration > r.length_mm * 1e-3 / r.speed_mm_s
    s = summarize(rows)
    assert s["moves"] == 3
    assert s["replan_phase_fallbacks"] == sum(r.replan_phase_fallback for r in rows)
    assert math.isclose(s["max_replan_phase_deviation_um"], max(r.replan_phase_deviation_um for r in rows))
    assert np.isfinite(s["mean_phase_over_path_duration"])
