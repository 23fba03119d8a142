import calendar

from phri_intent.report.bench_pages import (
    LATENCY_BEGIN,
    LATENCY_END,
    STREAMING_BEGIN,
    STREAMING_END,
    latency_section,
    streaming_vs_window_section,
)

WHEN = calendar.timegm((2024, 5, 6, 7, 8, 0, 0, 0, 0))


def test_latency_section() -> None:
    report = {
        "results": [
            {
                "mode": "window-eager",
                "steps": 3,
                "p50_ms": 1.23456,
                "p99_ms": 2.5,
                "max_ms": 3.0,
                "speedup_vs_window_eager": 1.0,
            }
        ],
        "server_roundtrip": {"p50_ms": 0.4, "p99_ms": 0.9},
    }
    text = latency_section(
        report, " python bench/latency.py --steps 3 ", when=WHEN, cpu_count=2, load=1.25
    )
    lines = text.split("\n")
    assert lines[0] == LATENCY_BEGIN and lines[-1] == LATENCY_END
    assert lines[2] == (
        "`python bench/latency.py --steps 3` (2024-05-06 07:08 UTC, 2 CPU cores, "
        "1-min load average 1.2 at the end):"
    )
    assert "| window-eager | 3 | 1.235 | 2.500 | 3.000 | 1.0 |" in lines
    assert "Server round trip (separate process, ipc://): p50 0.400 ms, p99 0.900 ms." in lines


def _mode(rms: float, **extra: float) -> dict:
    hs = {h: rms for h in ("5", "10", "20", "50")}
    return {"e_rms_mm": hs, "e_max_mm": {h: 2 * rms for h in hs}, **extra}


def test_streaming_vs_window_section() -> None:
    result = {
        "dataset": "real",
        "episodes": {"train": 5, "val": 1, "test": 2},
        "train_samples": 1000,
        "train_config": {"epochs": 3},
        "window": _mode(1.0, train_wall_s=12.34),
        "streaming": _mode(1.1, train_wall_s=2.0),
        "streaming-equal-time": _mode(0.9, train_wall_s=11.0, epochs=18),
        "constant-velocity": _mode(3.0),
    }
    text = streaming_vs_window_section(
        [result], "streaming", "why not", "cmd", threads=1, when=WHEN
    )
    lines = text.split("\n")
    assert lines[0] == STREAMING_BEGIN and lines[-1] == STREAMING_END
    assert "(2024-05-06 07:08 UTC, 1 torch thread(s)" in lines[2]
    assert "**real** (5 train / 1 val / 2 test episodes, 1000 training samples, 3 epochs):" in lines
    assert "| window | 12.3 | 1.00 | 1.00 | 1.00 | 1.00 | 2.00 | 2.00 |" in lines
    assert (
        "| streaming-equal-time (18 epochs) | 11.0 | 0.90 | 0.90 | 0.90 | 0.90 | 1.80 | 1.80 |"
        in lines
    )
    assert "| constant-velocity | - | 3.00 | 3.00 | 3.00 | 3.00 | 6.00 | 6.00 |" in lines
    assert "**Recommended default: `streaming`** — why not." in lines
