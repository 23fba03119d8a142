"""CSV trial folders: alignment on time, 6-DoF mappings, and clear errors on bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from synth_logs import T0, MakeTrial, expected_field, signal, write_topic

from phri_intent.data.csv_logs import find_trials, read_trial
from phri_intent.data.logs import LogFormatError
from phri_intent.data.mapping import TopicMapping, quaternion_to_rpy

torch.set_num_threads(1)

FIELDS = {
    "x": ("current_pose.csv", ("pose.position.x", "pose.position.y")),
    "xd": ("current_velocity.csv", ("twist.linear.x", "twist.linear.y")),
    "u_h": ("human_wrench.csv", ("wrench.force.x", "wrench.force.y")),
    "x_ref_r": ("robot_ref_pos.csv", ("pose.position.x", "pose.position.y")),
}


def expected(field: str, t_rel: np.ndarray) -> np.ndarray:
    file, cols = FIELDS[field]
    return np.stack([signal(file, c, t_rel) for c in cols], axis=1)


def test_read_trial_aligns_on_time_with_jitter_and_lost_samples(
    tmp_path: Path, make_trial: MakeTrial
) -> None:
    folder = make_trial(
        tmp_path / "alice" / "trial_1",
        n=300,
        jitter=0.002,
        drop={"human_wrench.csv": [0, 120, 121, 122], "current_velocity.csv": [299]},
        seed=3,
    )
    ep, rep = read_trial(folder)
    assert len(ep) == 300  # one sample per pose row, whatever the other topics lost
    assert ep.dof == 2
    assert ep.t[0] == 0.0
    t_rel = ep.t + (rep.t0_abs_s - T0)  # the pose's own relative times
    for field, (file, cols) in FIELDS.items():
        want = expected_field(folder, file, cols, t_rel)
        np.testing.assert_allclose(getattr(ep, field), want, atol=1e-5, err_msg=field)
    assert np.all(np.isnan(ep.u_r)) and np.all(np.isnan(ep.x_ref_h))
    by_field = {a.field: a for a in rep.topics}
    assert by_field["u_h"].n_samples == 296
    assert by_field["u_h"].n_gaps == 1  # the 4-sample hole (~32 ms) in the wrench
    assert by_field["x"].n_gaps == 0
    assert by_field["xd"].n_outside >= 1  # pose samples after the velocity's last one
    assert ep.meta.episode_id == "alice/trial_1"
    assert ep.meta.subject == "alice"
    assert ep.meta.source == "csv"
    assert ep.meta.controller == "cgt"
    assert ep.meta.path == str(folder)


def test_held_end_values_beyond_a_topics_range(tmp_path: Path, make_trial: MakeTrial) -> None:
    folder = make_trial(tmp_path / "s" / "trial_1", n=50, drop={"human_wrench.csv": [0, 1]})
    ep, _ = read_trial(folder)
    # The wrench starts at sample 2: samples 0 and 1 hold its first value, not row 0's.
    first = signal("human_wrench.csv", "wrench.force.x", np.array([2 * 0.008]))[0]
    assert ep.u_h[0, 0] == pytest.approx(first, abs=1e-5)
    assert ep.u_h[1, 0] == pytest.approx(first, abs=1e-5)


def test_time_source_header_vs_receive(tmp_path: Path) -> None:
    """Header stamps match across topics; receive times lag: the two sources differ."""
    folder = tmp_path / "s" / "trial_1"
    folder.mkdir(parents=True)
    n = 40
    t_abs = T0 + np.arange(n) * 0.008
    for file, lag in (
        ("current_pose.csv", 0.0),
        ("current_velocity.csv", 0.004),
        ("human_wrench.csv", 0.004),
        ("robot_ref_pos.csv", 0.0),
    ):
        fields = next(c for f, c in FIELDS.values() if f == file)
        cols = {c: signal(file, c, t_abs - T0) for c in fields}
        write_topic(folder / file, t_abs + lag, t_abs, cols)
    ep_h, rep_h = read_trial(folder)
    ep_r, rep_r = read_trial(folder, TopicMapping(time_source="receive"))
    t_rel = np.arange(n) * 0.008
    np.testing.assert_allclose(ep_h.u_h, expected("u_h", t_rel), atol=1e-6)
    assert max(a.max_offset_s for a in rep_h.topics) < 1e-6
    # On receive times the wrench looks 4 ms late: its values are those of 4 ms earlier.
    late = expected("u_h", np.clip(t_rel - 0.004, 0.0, None))
    np.testing.assert_allclose(ep_r.u_h, late, atol=1e-5)
    assert not np.allclose(ep_r.u_h, ep_h.u_h, atol=1e-4)


def test_missing_column_names_file_column_and_lists_columns(
    tmp_path: Path, make_trial: MakeTrial
) -> None:
    folder = make_trial(tmp_path / "s" / "trial_1", n=30)
    df = pd.read_csv(folder / "human_wrench.csv").drop(columns=["wrench.force.y"])
    df.to_csv(folder / "human_wrench.csv", index=False)
    with pytest.raises(LogFormatError) as e:
        read_trial(folder)
    msg = str(e.value)
    assert "human_wrench.csv" in msg and "'wrench.force.y'" in msg and "wrench.force.x" in msg


def test_non_numeric_cell_names_file_column_and_row(tmp_path: Path, make_trial: MakeTrial) -> None:
    folder = make_trial(tmp_path / "s" / "trial_1", n=30)
    df = pd.read_csv(folder / "current_velocity.csv")
    df["twist.linear.x"] = df["twist.linear.x"].astype(object)
    df.loc[7, "twist.linear.x"] = "abc"
    df.to_csv(folder / "current_velocity.csv", index=False)
    with pytest.raises(LogFormatError, match=r"current_velocity\.csv.*'twist\.linear\.x'.*row 7"):
        read_trial(folder)


@pytest.mark.parametrize("cell", ["nan", "", "inf"])
def test_nonfinite_is_an_error_by_default(tmp_path: Path, make_trial: MakeTrial, cell: str) -> None:
    folder = make_trial(tmp_path / "s" / "trial_1", n=30)
    df = pd.read_csv(folder / "current_pose.csv")
    df["pose.position.y"] = df["pose.position.y"].astype(object)
    df.loc[9, "pose.position.y"] = cell
    df.to_csv(folder / "current_pose.csv", index=False)
    with pytest.raises(LogFormatError, match=r"current_pose\.csv.*'pose\.position\.y'.*row 9"):
        read_trial(folder)
    ep, _ = read_trial(folder, allow_nonfinite=True)
    assert not np.isfinite(ep.x[9, 1])
    assert np.isfinite(ep.x[8, 1]) and np.isfinite(ep.x[9, 0])


def test_missing_file_lists_folder(tmp_path: Path, make_trial: MakeTrial) -> None:
    folder = make_trial(tmp_path / "s" / "trial_1", n=30)
    (folder / "robot_ref_pos.csv").unlink()
    with pytest.raises(LogFormatError, match=r"robot_ref_pos\.csv.*current_pose\.csv"):
        read_trial(folder)


def test_non_increasing_time_is_reported(tmp_path: Path, make_trial: MakeTrial) -> None:
    folder = make_trial(tmp_path / "s" / "trial_1", n=30)
    df = pd.read_csv(folder / "human_wrench.csv")
    df.loc[12, "header.stamp.nsecs"] = df.loc[10, "header.stamp.nsecs"]
    df.to_csv(folder / "human_wrench.csv", index=False)
    with pytest.raises(LogFormatError, match=r"human_wrench\.csv.*increase.*row 12"):
        read_trial(folder)


def test_find_trials_natural_order(tmp_path: Path, make_trial: MakeTrial) -> None:
    for rel in ("b/trial_10", "b/trial_2", "b/trial_1", "a/trial_3", "a/deeper/trial_1"):
        make_trial(tmp_path / rel, n=10)
    names = [str(p.relative_to(tmp_path)) for p in find_trials(tmp_path)]
    assert names == ["a/deeper/trial_1", "a/trial_3", "b/trial_1", "b/trial_2", "b/trial_10"]
    assert find_trials(tmp_path / "b" / "trial_2") == [tmp_path / "b" / "trial_2"]


def test_six_dof_mapping_converts_quaternions(tmp_path: Path, make_trial: MakeTrial) -> None:
    from scipy.spatial.transform import Rotation

    folder = make_trial(tmp_path / "s" / "trial_1", n=60)
    t = np.arange(60) * 0.008
    # roll crosses +-pi: unwrapping must keep it continuous.
    rpy = np.stack([np.pi - 0.05 + 2.0 * t, 0.1 * np.sin(t), 0.3 * t], axis=1)
    q = Rotation.from_euler("xyz", rpy).as_quat()  # (x, y, z, w)
    for file in ("current_pose.csv", "robot_ref_pos.csv"):
        df = pd.read_csv(folder / file)
        for i, a in enumerate("xyzw"):
            df[f"pose.orientation.{a}"] = q[:, i]
        df.to_csv(folder / file, index=False, float_format="%.17g")
    for file, prefix in (
        ("current_velocity.csv", "twist.angular"),
        ("human_wrench.csv", "wrench.torque"),
    ):
        df = pd.read_csv(folder / file)
        for a in "xyz":
            df[f"{prefix}.{a}"] = 0.25
        df.to_csv(folder / file, index=False)
    ep, _ = read_trial(folder, TopicMapping.six_dof())
    assert ep.dof == 6
    np.testing.assert_allclose(ep.x[:, 3:], rpy, atol=1e-6)
    np.testing.assert_allclose(ep.xd[:, 3:], 0.25)
    np.testing.assert_allclose(ep.x[:, 2], 0.045, atol=1e-9)
    np.testing.assert_allclose(quaternion_to_rpy(q), rpy, atol=1e-9)


# --- issue 22: a log cut in the middle of a line, in any topic, or a pose log cut short
@pytest.mark.parametrize("file", [f for f, _ in FIELDS.values()])
def test_a_line_cut_short_in_any_topic_names_file_line_and_field(
    tmp_path: Path, make_trial: MakeTrial, file: str
) -> None:
    folder = make_trial(tmp_path / "p" / "trial_1", n=300)
    lines = (folder / file).read_text().splitlines()
    header = lines[0].split(",")
    lines[200] = ",".join(lines[200].split(",")[:6])  # a killed recorder's last line
    (folder / file).write_text("\n".join(lines[:201]))
    with pytest.raises(LogFormatError) as exc:
        read_trial(folder)
    msg = str(exc.value)
    assert file in msg and "line 201" in msg and repr(header[6]) in msg


def test_a_pose_log_cut_short_at_a_line_end_is_refused_not_shortened(
    tmp_path: Path, make_trial: MakeTrial
) -> None:
    from phri_intent.data.plausibility import ImplausibleDataError

    folder = make_trial(tmp_path / "p" / "trial_1", n=300)
    pose = folder / "current_pose.csv"
    pose.write_text("\n".join(pose.read_text().splitlines()[:151]) + "\n")
    with pytest.raises(ImplausibleDataError, match="current_pose.csv.*truncated pose log"):
        read_trial(folder)
    ep, _ = read_trial(folder, allow_implausible=True)  # accepted only when asked, warned
    assert len(ep) == 150


def test_an_unterminated_last_line_with_every_field_is_read(
    tmp_path: Path, make_trial: MakeTrial
) -> None:
    """Documented: a complete last line without its newline is data, not a cut line."""
    folder = make_trial(tmp_path / "p" / "trial_1", n=300)
    for file, _ in FIELDS.values():
        text = (folder / file).read_text()
        (folder / file).write_text(text.rstrip("\n"))
    ep, _ = read_trial(folder)
    assert len(ep) == 300
