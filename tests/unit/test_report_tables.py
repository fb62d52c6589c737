"""The motion-quality tables of the reports: each figure beside the real row's, as a ratio."""

import math

from posegpt.reports.tables import quality_summary_table, quality_table


def test_figures_get_their_ratio_to_the_real_row_and_undefined_ones_a_dash():
    table = quality_table(
        {
            "Real clips": {"skating_ratio": 0.07, "foot_sliding_cm_s": math.nan},
            "Reconstructed": {"skating_ratio": 0.14, "foot_sliding_cm_s": 3.0},
        }
    ).splitlines()
    assert table[0] == "| | Skating ratio → | Foot sliding (cm/s) → |"
    assert table[2] == "| Real clips | 0.070 | - |"
    assert table[3] == "| Reconstructed | 0.140 (2.00x) | 3.000 |"  # no ratio to an undefined real


def test_protocol_rows_show_mean_and_interval_and_keep_absent_figures_blank():
    rows = {
        "Real": {"skating_ratio": {"mean": 0.05, "ci95": 0.01}},
        "PoseGPT": {
            "skating_ratio": {"mean": 0.08, "ci95": 0.02},
            "jerk_m_s3": {"mean": 90.0, "ci95": 1.0},
        },
    }
    lines = quality_summary_table(rows).splitlines()
    assert lines[0] == "| | Skating ratio → | Jerk (m/s³) → |"
    assert lines[2] == "| Real | 0.050 ± 0.010 |  |"
    assert lines[3] == "| PoseGPT | 0.080 ± 0.020 (1.60x) | 90.000 ± 1.000 |"
