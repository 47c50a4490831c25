"""Attitude files: quaternions (scalar last) or matrices, inertial -> sensor; bad input."""

from __future__ import annotations

import numpy as np
import pytest

from alignest.errors import InputError
from alignest.geometry.rotations import rotation_matrix
from alignest.stars.attitude_file import (
    ORTHONORMAL_TOLERANCE,
    UNIT_TOLERANCE,
    matrix_to_quaternion,
    quaternion_to_matrix,
    read_attitude_file,
    write_attitude_file,
)


def _rotations(n, seed=3):
    rng = np.random.default_rng(seed)
    return rotation_matrix(rng.normal(0.0, 1.0, (n, 3)))


def test_quaternion_convention_is_shusters_scalar_last():
    # q = (n sin(t/2), cos(t/2)) is exp([[t n]]): the passive rotation of the axes
    t, n = 0.7, np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    q = np.concatenate([n * np.sin(t / 2), [np.cos(t / 2)]])
    assert np.allclose(quaternion_to_matrix(q), rotation_matrix(t * n), atol=1e-15)
    # 90 deg about z: the new x axis is the old y axis, so U = A V has U_x = V_y
    a = quaternion_to_matrix([0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)])
    assert np.allclose(a, [[0, 1, 0], [-1, 0, 0], [0, 0, 1]], atol=1e-15)
    assert np.allclose(matrix_to_quaternion(a), [0, 0, np.sqrt(0.5), np.sqrt(0.5)])
    # q and -q are one attitude
    assert np.allclose(quaternion_to_matrix(-q), quaternion_to_matrix(q))


@pytest.mark.parametrize("form", ["quaternion", "matrix"])
def test_round_trip(tmp_path, form):
    m = _rotations(7)
    labels = [0, 1, 2, "dark-3", 4, 5, 6]
    p = write_attitude_file(tmp_path / "a.csv", labels, m, form=form, comments=["test"])
    att = read_attitude_file(p)
    assert att.form == form and att.labels == tuple(labels)
    assert np.allclose(att.matrices, m, atol=1e-15)
    assert att.lines == tuple(range(3, 10))  # comment, header, then rows
    got, entries = att.for_frames([4, "dark-3"])
    assert entries == [4, 3] and np.allclose(got, m[[4, 3]])


def test_tolerances_normalise_within_and_refuse_beyond(tmp_path):
    q = matrix_to_quaternion(_rotations(1)[0])
    p = tmp_path / "q.csv"
    scale = 1.0 + 0.5 * UNIT_TOLERANCE
    p.write_text("frame,q1,q2,q3,q4\n" + "7," + ",".join(repr(float(v * scale)) for v in q) + "\n")
    att = read_attitude_file(p)
    assert np.allclose(att.matrices[0], quaternion_to_matrix(q), atol=1e-14)
    assert att.defect[0] == pytest.approx(0.5 * UNIT_TOLERANCE, rel=1e-6)
    p.write_text("# c\nframe,q1,q2,q3,q4\n7," + ",".join(repr(float(v * 1.001)) for v in q)
                 + "\n")
    with pytest.raises(InputError, match=rf"{p}, line 3 \(frame 7\): the quaternion .* norm "
                                         r"1.001.*tolerance 1e-05"):
        read_attitude_file(p)
    m = _rotations(1)[0]
    mm = tmp_path / "m.csv"
    bent = m + np.diag([0.3 * ORTHONORMAL_TOLERANCE, 0.0, 0.0])
    write_attitude_file(mm, ["a"], bent[None], form="matrix")
    att = read_attitude_file(mm)
    assert np.abs(att.matrices[0] @ att.matrices[0].T - np.eye(3)).max() < 1e-14
    assert np.abs(att.matrices[0] - m).max() < ORTHONORMAL_TOLERANCE
    write_attitude_file(mm, ["a"], (m + np.diag([1e-3, 0, 0]))[None], form="matrix")
    with pytest.raises(InputError, match=r"line 2 \(frame 'a'\): the matrix is not orthonormal"):
        read_attitude_file(mm)
    write_attitude_file(mm, ["a"], (m * np.array([[1], [1], [-1]]))[None], form="matrix")
    with pytest.raises(InputError, match="a reflection, not a rotation"):
        read_attitude_file(mm)


@pytest.mark.parametrize("text, message", [
    ("frame,q1,q2,q3\n0,0,0,0\n", r"missing q4"),
    ("frame,q1,q2,q3,q4,m11\n0,0,0,0,1,1\n", "mixes quaternion"),
    ("frame,q1,q2,q3,q4,time\n0,0,0,0,1,5\n", "unknown column"),
    ("frame,m11,m12\n0,1,0\n", r"missing m13"),
    ("frame,q1,q2,q3,q4\n0,0,0,0\n", r"line 2: expected 5 fields"),
    ("frame,q1,q2,q3,q4\n0,0,0,x,1\n", r"line 2 \(frame 0\): q3 is not a number"),
    ("frame,q1,q2,q3,q4\n0,0,0,nan,1\n", r"q3 must be finite"),
    ("frame,q1,q2,q3,q4\n,0,0,0,1\n", r"line 2: frame is empty"),
    ("frame,q1,q2,q3,q4\n3,0,0,0,1\n3,0,0,0,1\n", r"line 3 \(frame 3\): frame 3 is given twice "
                                                  r"\(first on line 2\)"),
    ("frame,q1,q2,q3,q4\n", "no frames"),
    ("x,y\n", "missing required column"),
])
def test_bad_files_name_file_and_line(tmp_path, text, message):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(InputError, match=message) as err:
        read_attitude_file(p)
    assert str(p) in str(err.value)


def test_missing_frame_names_the_file_and_the_frame(tmp_path):
    p = write_attitude_file(tmp_path / "a.csv", [0, 1], _rotations(2), form="quaternion")
    att = read_attitude_file(p)
    with pytest.raises(InputError, match=rf"{p}: no attitude for frame 5 \(s.csv\) \(1 more "
                                         r"frame\(s\) missing\)"):
        att.for_frames([0, 5, 6], starlist="s.csv")
    with pytest.raises(InputError, match="cannot read attitude file"):
        read_attitude_file(tmp_path / "none.csv")
