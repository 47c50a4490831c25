"""The frames table beside a star list made from images (alignest.stars.frames_table)."""

from __future__ import annotations

import pytest

from alignest.errors import InputError
from alignest.stars import attitude_file, read_starlist, starlist
from alignest.stars._csvio import frame_label
from alignest.stars.frames_table import FrameInfo, frames_table_path, read_frames_table

HEADER = "frame,file,time,width,height\n"


def _table(tmp_path, text: str, name: str = "stars.frames.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_path_beside_the_star_list(tmp_path):
    assert frames_table_path(tmp_path / "stars.csv") == tmp_path / "stars.frames.csv"
    assert frames_table_path("a/b.list.csv").as_posix() == "a/b.list.frames.csv"


def test_happy_path(tmp_path):
    # a byte-order mark, comments, blank lines, header names in any case and order, extra
    # columns ignored, file and time optional
    path = _table(tmp_path, "\ufeff# written by hand\n"
                            "Height,FRAME,Width,time,file,exposure\n"
                            "768,0,1024,2019-07-29T20:47:26,a.tiff,2.0\n"
                            "\n"
                            "# the second image\n"
                            "768,1,1024,,b.tiff,2.0\n"
                            "600,wide,800,2019.5,,\n")
    got = read_frames_table(path)
    assert list(got) == [0, 1, "wide"]
    assert got[0] == FrameInfo(frame=0, file="a.tiff", time="2019-07-29T20:47:26",
                               width=1024, height=768, line=3)
    assert got[1].time == "" and got[1].line == 6
    assert (got["wide"].width, got["wide"].height, got["wide"].file) == (800, 600, "")
    # only the required columns
    got = read_frames_table(_table(tmp_path, "frame,width,height\n3,640,480\n", "min.csv"))
    assert got == {3: FrameInfo(frame=3, file="", time="", width=640, height=480, line=2)}


def test_frame_labels_are_the_star_lists(tmp_path):
    """One parser for the frame labels of star lists, attitude files and frames tables: the
    same text gives the same label (01 -> 1, a name stays a str)."""
    assert starlist._frame_label is frame_label and attitude_file._frame_label is frame_label
    sl = tmp_path / "s.csv"
    sl.write_text("star,x,y,frame\nHIP 1,1,2,01\nHIP 2,3,4,cam B\n")
    table = read_frames_table(_table(tmp_path, "frame,width,height\n01,10,10\ncam B,10,10\n"))
    assert list(dict.fromkeys(read_starlist(sl).frame.tolist())) == list(table) == [1, "cam B"]


@pytest.mark.parametrize("body, message", [
    # a frame given twice, also as another spelling of the same number
    ("0,a,,1024,768\n1,b,,1024,768\n0,c,,1024,768\n",
     "line 4: frame 0 is given twice (first on line 2)"),
    ("7,a,,1024,768\n007,b,,1024,768\n", "line 3: frame 7 is given twice (first on line 2)"),
    # an empty frame
    ("0,a,,1024,768\n,b,,1024,768\n", "line 3: frame is empty"),
    # width and height: whole numbers of pixels, > 0
    ("0,a,,1024.5,768\n", "line 2: width must be a whole number of pixels, got '1024.5'"),
    ("0,a,,wide,768\n", "line 2: width must be a whole number of pixels, got 'wide'"),
    ("0,a,,1024,\n", "line 2: height must be a whole number of pixels, got ''"),
    ("0,a,,-1024,768\n", "line 2: width must be > 0 pixels, got -1024"),
    ("0,a,,1024,0\n", "line 2: height must be > 0 pixels, got 0"),
    # a row with the wrong number of fields
    ("0,a,,1024\n", "line 2: expected 5 fields as in the header, got 4"),
])
def test_bad_rows_name_the_file_and_line(tmp_path, body, message):
    path = _table(tmp_path, HEADER + body)
    with pytest.raises(InputError) as exc:
        read_frames_table(path)
    assert str(exc.value) == f"{path}, {message}"


@pytest.mark.parametrize("header, missing", [
    ("frame,file,time,height\n", "width"),
    ("file,width,height\n", "frame"),
    ("frame,file\n", "width, height"),
])
def test_missing_columns(tmp_path, header, missing):
    path = _table(tmp_path, header + "0,a,1\n")
    with pytest.raises(InputError, match=rf"^{path}, line 1: missing required column\(s\) "
                                         rf"{missing}; the header has "):
        read_frames_table(path)


def test_empty_tables_and_unreadable_files(tmp_path):
    with pytest.raises(InputError, match="the frames table has a header but no frames"):
        read_frames_table(_table(tmp_path, HEADER + "# no rows\n"))
    with pytest.raises(InputError, match="empty file, expected a header line"):
        read_frames_table(_table(tmp_path, ""))
    with pytest.raises(InputError, match=r"^cannot read frames table '.*missing\.csv'"):
        read_frames_table(tmp_path / "missing.csv")
    bad = tmp_path / "latin1.csv"
    bad.write_bytes(b"frame,file,width,height\n0,caf\xe9.tiff,10,10\n")
    with pytest.raises(InputError, match=r"^cannot read frames table '.*latin1\.csv'"):
        read_frames_table(bad)
