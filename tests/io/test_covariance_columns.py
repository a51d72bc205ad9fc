"""One spelling of the covariance columns: written ``cxx_mm2 … czz_mm2``, the unsuffixed ``cxx … czz`` read as the same."""

import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.io.checks import read_checks, write_checks
from aimmcal.io.formats import COVARIANCE_ALIASES, COVARIANCE_COLUMNS
from aimmcal.kinematics import kuka_kr500
from aimmcal.metrology.files import load_point_set

MODEL = kuka_kr500()
ROW = "0.25,S1,10,20,-30,40,50,60,3500,4300,1500"


def test_checks_are_written_with_the_unit_suffix_and_read_back(tmp_path):
    C = np.diag([1e-4, 2e-4, 3e-4])[None]
    q = np.deg2rad([[10, 20, -30, 40, 50, 60]])
    write_checks(tmp_path / "c.csv", [(0.5, ["S1"], q, np.array([[3500.0, 4300.0, 1500.0]]), C)], MODEL)
    header = next(line for line in (tmp_path / "c.csv").read_text().splitlines() if not line.startswith("#"))
    assert header.endswith(",".join(COVARIANCE_COLUMNS))
    ((t, stations, m),) = read_checks(tmp_path / "c.csv", MODEL)
    assert t == 0.5 and stations == ("S1",)
    np.testing.assert_array_equal(m.covariance_mm2, C[0])


@pytest.mark.parametrize("columns", [COVARIANCE_COLUMNS, tuple(COVARIANCE_ALIASES)])
def test_both_spellings_read_the_same(tmp_path, columns):
    head = "time_h,station,q1,q2,q3,q4,q5,q6,x,y,z," + ",".join(columns)
    (tmp_path / "c.csv").write_text(f"{head}\n{ROW},1,0.1,0,2,0,3\n")
    ((_, _, m),) = read_checks(tmp_path / "c.csv", MODEL)
    np.testing.assert_array_equal(m.covariance_mm2, [[1, 0.1, 0], [0.1, 2, 0], [0, 0, 3]])


def test_one_column_in_both_spellings_is_refused(tmp_path):
    head = "time_h,station,q1,q2,q3,q4,q5,q6,x,y,z,cxx,cxx_mm2,cxy_mm2,cxz_mm2,cyy_mm2,cyz_mm2,czz_mm2"
    (tmp_path / "c.csv").write_text(f"{head}\n{ROW},1,1,0.1,0,2,0,3\n")
    with pytest.raises(DataError, match=r"c\.csv:1: duplicate column 'cxx_mm2'"):
        read_checks(tmp_path / "c.csv", MODEL)


def test_point_set_reads_the_unsuffixed_spelling(tmp_path):
    (tmp_path / "p.csv").write_text("point_id,x_mm,y_mm,z_mm,cxx,cxy,cxz,cyy,cyz,czz\nP1,1,2,3,1,0.1,0,2,0,3\n")
    ps = load_point_set(tmp_path / "p.csv")
    np.testing.assert_array_equal(ps.covariances[0], [[1, 0.1, 0], [0.1, 2, 0], [0, 0, 3]])
