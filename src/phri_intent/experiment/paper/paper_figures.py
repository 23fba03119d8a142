"""The paper's own figures, printed beside ours (reproduce report and real-data page).

One source for each table: the reproduce report reads the means of Table II, the real-data
page its means and standard deviations.
"""

from __future__ import annotations

#: Table I: e_MAX (mm) per model M_k, by horizon (string keys, as in ``results.json``).
PAPER_TABLE_I_EMAX = {
    "M0": {"5": 11.1, "10": 12.0, "20": 14.3, "50": 24.4},
    "M1": {"5": 4.7, "10": 5.0, "20": 5.9, "50": 13.7},
    "M2": {"5": 4.1, "10": 4.2, "20": 4.9, "50": 13.5},
    "M3": {"5": 3.0, "10": 3.2, "20": 3.9, "50": 10.6},
}

#: Table II (Case I, new trajectory), mm: (mean, std) per horizon, after three iterations
#: (M_3) and after transfer learning (M_TL).
PAPER_TABLE_II_MEAN_STD = {
    "M_3": {
        "e_rms_mm": {5: (1.13, 0.034), 10: (1.15, 0.026), 20: (1.15, 0.017), 50: (2.71, 0.052)},
        "e_max_mm": {5: (9.60, 10.9), 10: (9.65, 10.8), 20: (9.96, 10.6), 50: (19.4, 5.43)},
    },
    "M_TL": {
        "e_rms_mm": {5: (0.89, 0.049), 10: (0.95, 0.056), 20: (1.03, 0.060), 50: (1.68, 0.092)},
        "e_max_mm": {5: (3.15, 0.79), 10: (3.36, 0.60), 20: (3.62, 0.40), 50: (12.6, 2.54)},
    },
}

#: Table II's means as the reproduce report holds them: ``before`` (M_3) and ``after``
#: (M_TL) transfer, by metric and horizon (string keys).
PAPER_TABLE_II = {
    when: {
        metric: {str(h): mean for h, (mean, _) in by_h.items()}
        for metric, by_h in PAPER_TABLE_II_MEAN_STD[model].items()
    }
    for when, model in (("before", "M_3"), ("after", "M_TL"))
}

#: Table III: minutes of collection and training per iteration and per transfer.
PAPER_TABLE_III_MIN = {
    "iteration_collect": 60.0,
    "iteration_train": 45.0,
    "transfer_collect": 5.0,
    "transfer_train": 4.0,
}
