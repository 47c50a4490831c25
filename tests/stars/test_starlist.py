"""Star-list CSV: schema, round trip, and errors that name file and line."""

from __future__ import annotations

import re

import numpy as np
import pytest

from alignest.errors import InputError
from alignest.stars.starlist import StarList, read_starlist, write_starlist


def loc(path, line: int) -> str:
    return re.escape(f"{path}, line {line}")


GOOD = """\
# blips of one test image
# second comment

star, x, y, sigma, swath, note, hip
HR 4104, 556.46, 205.279, 0.5, 0, , HIP 51172
  , 882.87, 402.591, 0.25, 0, unidentified,
hip46390, -1.5e2, 1e-3, 2, A, "comma, in note", HIP 46390
"""


def test_read_starlist(tmp_path):
    path = tmp_path / "list.csv"
    path.write_text(GOOD)
    sl = read_starlist(path)
    assert len(sl) == 3
    assert sl.star.tolist() == ["HR 4104", "", "HIP 46390"]
    np.testing.assert_array_equal(sl.x, [556.46, 882.87, -150.0])
    np.testing.assert_array_equal(sl.y, [205.279, 402.591, 1e-3])
    np.testing.assert_array_equal(sl.sigma, [0.5, 0.25, 2.0])
    assert sl.frame.tolist() == [0, 0, "A"]  # 'swath' is an alias of 'frame'
    assert sl.note.tolist() == ["", "unidentified", "comma, in note"]
    assert sl.extra["hip"].tolist() == ["HIP 51172", "", "HIP 46390"]
    assert sl.line_numbers.tolist() == [5, 6, 7]
    assert sl.path == path
    assert sl.identified.tolist() == [True, False, True]
    assert sl.where(1) == f"{path}, line 6"
    assert sl.xy.shape == (3, 2)


def test_round_trip(tmp_path):
    first = tmp_path / "a.csv"
    first.write_text(GOOD)
    sl = read_starlist(first)
    second = write_starlist(tmp_path / "b.csv", sl, comments=["generated", "two lines"])
    text = second.read_text()
    assert text.startswith("# generated\n# two lines\nstar,hip,x,y,sigma,frame,note\n")
    back = read_starlist(second)
    for name in ("star", "x", "y", "sigma", "frame", "note"):
        np.testing.assert_array_equal(getattr(back, name), getattr(sl, name), err_msg=name)
    assert back.extra.keys() == sl.extra.keys()
    np.testing.assert_array_equal(back.extra["hip"], sl.extra["hip"])
    assert back.line_numbers.tolist() == [4, 5, 6]


def test_round_trip_exact_floats_minimal_columns(tmp_path):
    rng = np.random.default_rng(3)
    x, y = rng.normal(size=(2, 20)) * 1e3
    sl = StarList(x=x, y=y)
    assert sl.sigma is None and sl.frame.tolist() == [0] * 20 and not sl.identified.any()
    back = read_starlist(write_starlist(tmp_path / "m.csv", sl))
    np.testing.assert_array_equal(back.x, x)
    np.testing.assert_array_equal(back.y, y)
    assert back.sigma is None and back.frame.tolist() == [0] * 20


def test_in_memory_validation():
    with pytest.raises(InputError, match="star list row 1: x must be finite"):
        StarList(x=[1.0, np.nan], y=[0.0, 0.0])
    with pytest.raises(InputError, match="star list row 0: sigma must be finite and > 0"):
        StarList(x=[1.0], y=[0.0], sigma=[0.0])
    with pytest.raises(InputError, match="malformed star identifier"):
        StarList(x=[1.0], y=[0.0], star=["46390"])
    with pytest.raises(InputError, match="clashes"):
        StarList(x=[1.0], y=[0.0], extra={"Sigma": ["1"]})
    sl = StarList(x=[1.0], y=[2.0], star=["hr 1"], note=["a\nb"])
    assert sl.star[0] == "HR 1"
    with pytest.raises(ValueError):
        sl.x[0] = 3.0


def test_frame_labels_keep_their_type():
    sl = StarList(x=[1.0, 2.0, 3.0], y=[0.0, 0.0, 0.0], frame=[0, "A", np.int64(2)])
    assert sl.frame.tolist() == [0, "A", 2]
    assert [type(f) for f in sl.frame] == [int, str, int]
    with pytest.raises(InputError, match="star list row 0: frame must be an int or a str"):
        StarList(x=[1.0], y=[0.0], frame=[1.5])
    with pytest.raises(InputError, match="star list row 0: frame label is empty"):
        StarList(x=[1.0], y=[0.0], frame=[" "])


def test_write_rejects_line_breaks(tmp_path):
    sl = StarList(x=[1.0], y=[2.0], note=["a\nb"])
    with pytest.raises(InputError, match="star list row 0: note contains a line break"):
        write_starlist(tmp_path / "x.csv", sl)
    assert not (tmp_path / "x.csv").exists()


HEADER = "star,x,y,sigma,frame\n"


@pytest.mark.parametrize(
    "body, line, message",
    [
        ("star,x,sigma\nHR 1,1,1\n", 1, "missing required column.*y"),
        ("x,y\n1,2\n", 1, "missing required column.*star"),
        ("# c\n\nstar,x,y,frame,swath\n", 3, "repeated"),
        (HEADER + "HR 1,1,2,1,0\nHR 2,abc,2,1,0\n", 3, r"\(star HR 2\): x is not a number: 'abc'"),
        (HEADER + "HR 1,1,,1,0\n", 2, "y is empty"),
        (HEADER + "# skip\nHR 1,1,inf,1,0\n", 3, "y must be finite, got 'inf'"),
        (HEADER + ",nan,1,1,0\n", 2, "x must be finite"),
        (HEADER + "HR 1,1,2,0,0\n", 2, "sigma must be > 0, got '0'"),
        (HEADER + "HR 1,1,2,-0.5,0\n", 2, "sigma must be > 0"),
        (HEADER + "HR 1,1,2,big,0\n", 2, "sigma is not a number"),
        (HEADER + "HR 1,1,2,,0\n", 2, "sigma is empty"),
        (HEADER + "HR 1,1,2,1,\n", 2, "frame is empty"),
        (HEADER + "4104,1,2,1,0\n", 2, "malformed star identifier '4104'"),
        (HEADER + "HR 41O4,1,2,1,0\n", 2, "malformed star identifier 'HR 41O4'"),
        (HEADER + "HR 1,1,2,1\n", 2, "expected 5 fields as in the header, got 4"),
        (HEADER + 'HR 1,1,2,1,"0\n', 2, "CSV syntax error"),
    ],
)
def test_errors_name_file_and_line(tmp_path, body, line, message):
    path = tmp_path / "bad.csv"
    path.write_text(body)
    with pytest.raises(InputError, match=loc(path, line) + ".*" + message):
        read_starlist(path)


def test_empty_and_missing_files(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text("# only a comment\n")
    with pytest.raises(InputError, match=re.escape(f"{empty}: empty file")):
        read_starlist(empty)
    with pytest.raises(InputError, match="cannot read star list"):
        read_starlist(tmp_path / "nope.csv")
    header_only = tmp_path / "h.csv"
    header_only.write_text("star,x,y\n")
    assert len(read_starlist(header_only)) == 0


def test_subset_and_with_stars(tmp_path):
    path = tmp_path / "list.csv"
    path.write_text(GOOD)
    sl = read_starlist(path)
    sub = sl.subset([2, 0])
    assert sub.star.tolist() == ["HIP 46390", "HR 4104"]
    assert sub.line_numbers.tolist() == [7, 5] and sub.extra["hip"][0] == "HIP 46390"
    filled = sl.with_stars(["HR 4104", "hip 1", "HIP 46390"])
    assert filled.star.tolist() == ["HR 4104", "HIP 1", "HIP 46390"]
    assert sl.star[1] == ""  # original unchanged


COVARIANCE = """\
star,x,y,sigma,sigma_x,sigma_y,rho_xy,mag,frame,note
,10.25,20.5,0.05,0.04,0.06,-0.25,-7.125,0,a.tif
HIP 1,30,40,0.1,0.1,0.1,0,-5.5,1,b.tif
"""


def test_covariance_columns_read_write_round_trip(tmp_path):
    path = tmp_path / "cov.csv"
    path.write_text(COVARIANCE)
    sl = read_starlist(path)
    np.testing.assert_array_equal(sl.sigma_x, [0.04, 0.1])
    np.testing.assert_array_equal(sl.sigma_y, [0.06, 0.1])
    np.testing.assert_array_equal(sl.rho_xy, [-0.25, 0.0])
    assert sl.extra["mag"].tolist() == ["-7.125", "-5.5"]  # kept verbatim
    cov = sl.covariance
    assert cov.shape == (2, 2, 2)
    np.testing.assert_allclose(cov[0], [[0.04**2, -0.25 * 0.04 * 0.06],
                                        [-0.25 * 0.04 * 0.06, 0.06**2]])
    back = read_starlist(write_starlist(tmp_path / "back.csv", sl))
    assert (tmp_path / "back.csv").read_text().splitlines()[0] == (
        "star,mag,x,y,sigma,sigma_x,sigma_y,rho_xy,frame,note")
    for name in ("x", "y", "sigma", "sigma_x", "sigma_y", "rho_xy"):
        np.testing.assert_array_equal(getattr(back, name), getattr(sl, name), err_msg=name)
    np.testing.assert_array_equal(back.extra["mag"], sl.extra["mag"])
    sub = sl.subset([1])
    assert sub.sigma_x.tolist() == [0.1] and sub.rho_xy.tolist() == [0.0]
    assert sl.with_stars(["HIP 2", "HIP 1"]).sigma_y.tolist() == [0.06, 0.1]
    plain = read_starlist(write_starlist(tmp_path / "plain.csv", StarList(x=[1.0], y=[2.0])))
    assert plain.sigma_x is None and plain.covariance is None


COV_HEADER = "star,x,y,sigma_x,sigma_y,rho_xy\n"


@pytest.mark.parametrize(
    "body, line, message",
    [
        ("star,x,y,sigma_x,sigma_y\n,1,2,1,1\n", 1,
         "covariance columns sigma_x, sigma_y, rho_xy come together.*not rho_xy"),
        ("# c\nstar,x,y,rho_xy\n,1,2,0\n", 2, "has rho_xy but not sigma_x, sigma_y"),
        (COV_HEADER + ",1,2,0.1,0.1,0\n,1,2,0,0.1,0\n", 3, "sigma_x must be > 0, got '0'"),
        (COV_HEADER + ",1,2,0.1,-1,0\n", 2, "sigma_y must be > 0, got '-1'"),
        (COV_HEADER + ",1,2,0.1,0.1,1\n", 2, r"rho_xy must satisfy \|rho_xy\| < 1, got '1'"),
        (COV_HEADER + ",1,2,0.1,0.1,-1.5\n", 2, r"\|rho_xy\| < 1, got '-1.5'"),
        (COV_HEADER + ",1,2,0.1,,0\n", 2, "sigma_y is empty"),
        (COV_HEADER + ",1,2,0.1,0.1,nan\n", 2, "rho_xy must be finite"),
        (COV_HEADER + ",1,2,x,0.1,0\n", 2, "sigma_x is not a number"),
    ],
)
def test_covariance_errors_name_file_and_line(tmp_path, body, line, message):
    path = tmp_path / "bad.csv"
    path.write_text(body)
    with pytest.raises(InputError, match=loc(path, line) + ".*" + message):
        read_starlist(path)


def test_covariance_in_memory_validation():
    with pytest.raises(InputError, match="come together: sigma_x, sigma_y given without rho_xy"):
        StarList(x=[1.0], y=[0.0], sigma_x=[1.0], sigma_y=[1.0])
    with pytest.raises(InputError, match=r"star list row 1: rho_xy must be finite with \|rho"):
        StarList(x=[1.0, 2.0], y=[0.0, 0.0], sigma_x=[1, 1], sigma_y=[1, 1], rho_xy=[0, 1])
    with pytest.raises(InputError, match="row 0: sigma_y must be finite with sigma_y > 0"):
        StarList(x=[1.0], y=[0.0], sigma_x=[1], sigma_y=[0], rho_xy=[0])
    with pytest.raises(InputError, match=r"sigma_x must have shape \(1,\)"):
        StarList(x=[1.0], y=[0.0], sigma_x=[1, 2], sigma_y=[1], rho_xy=[0])
    with pytest.raises(InputError, match="clashes"):
        StarList(x=[1.0], y=[0.0], extra={"rho_xy": ["0"]})


def _same(a: StarList, b: StarList):
    for name in ("x", "y", "star", "sigma", "frame", "note", "line_numbers", "sigma_x",
                 "sigma_y", "rho_xy"):
        u, v = getattr(a, name), getattr(b, name)
        assert (u is None) == (v is None), name
        if u is not None:
            assert u.dtype == v.dtype and u.tolist() == v.tolist(), name
            assert [type(t) for t in u.tolist()] == [type(t) for t in v.tolist()], name
    assert a.extra.keys() == b.extra.keys()
    for k in a.extra:
        assert a.extra[k].tolist() == b.extra[k].tolist()
    assert a.path == b.path


@pytest.mark.parametrize("body", [
    GOOD,
    "star,x,y\nHR 1,1,2\n\n  # indented comment\nHIP 7, 3.5 ,-4e-3\n",
    "STAR,X,Y,SIGMA_X,SIGMA_Y,RHO_XY,FRAME,mag\nHR 2,1,2,0.1,0.2,-0.3,img-1,5.5\n"
    ",3,4,0.1,0.1,0.9,7,\n",
])
def test_column_reader_equals_the_row_reader(tmp_path, body):
    from alignest.stars.starlist import _read_columns, _read_rows

    path = tmp_path / "list.csv"
    path.write_text(body, encoding="utf-8")
    fast = _read_columns(path, body)
    assert fast is not None  # the column path served it
    _same(fast, _read_rows(path, body))
    _same(read_starlist(path), fast)


def test_irregular_files_go_to_the_row_reader(tmp_path):
    """A quoted field over two lines is one CSV record but two star-list lines: the row
    reader names the first (as before); a bad value deep in a long file is named by its
    line, the first one when there are several."""
    from alignest.stars.starlist import _read_columns

    body = HEADER + 'HR 1,1,2,1,"0\nmore",\n'
    path = tmp_path / "two.csv"
    path.write_text(body)
    assert _read_columns(path, body) is None
    with pytest.raises(InputError, match=loc(path, 2) + ".*CSV syntax error"):
        read_starlist(path)
    rows = [f"HR {i + 1},{i}.5,2,1,{i // 30}" for i in range(3000)]
    rows[1700] = "HR 1701,1,2,0,56"  # sigma 0 at line 1702 ...
    rows[2500] = "HR 2501,x,2,1,83"  # ... before a bad x at line 2502
    path.write_text(HEADER + "\n".join(rows) + "\n")
    with pytest.raises(InputError, match=loc(path, 1702) + ".*sigma must be > 0"):
        read_starlist(path)
