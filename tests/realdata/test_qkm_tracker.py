"""QKM HL6 measured with a FARO laser tracker, 3 SMRs on the tool plate (real data, Alcatrazee/Robot_calibration).

Each row measures one of the three SMRs. The package fits all three as targets
(``tool[smr1].*`` …, robot ``tools:``), geometric and with joint-2/3 gravity compliance; a small
independent helper on the package's analytic Jacobian and keep order cross-checks the geometric
3-target fit, and ``calibrate`` on SMR 3's 21 rows alone is the single-tool path.
Skipped without ../shared.
"""

from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import identify_joint
from aimmcal.identification.identifiability import default_keep_order, scaled_columns
from aimmcal.identification.pipeline import calibrate
from aimmcal.io.importers import frame_from_three_points, read_smr_point_measurements
from aimmcal.kinematics import chain_transform, identification_jacobian, tcp_position
from aimmcal.kinematics.conventions import model_from_joint_axes
from aimmcal.transforms import apply, invert

DATASETS = Path(__file__).resolve().parents[3] / "shared" / "datasets"
QKM = DATASETS / "qkm_hl6_laser_tracker" / "data_points_cali"
OFFSET_DEG = (0.0, 0.0, -90.0, 0.0, 0.0, 0.0)  # model angle = controller reading + offset

#: Nominal POE axes in the user frame (ACS_on_two_dataset.m): links 491/350/350 mm, user offset (-590, 410).
AXIS_POINTS = np.array(
    [[-590, 410, 300], [-590, 410, 491], [-590, 410, 841], [-240, 410, 841], [-240, 410, 841], [-240, 410, 841]], dtype=float
)
AXIS_DIRECTIONS = np.array([[0, 0, 1], [0, 1, 0], [0, 1, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0]], dtype=float)


def _path(name: str) -> Path:
    path = QKM / name
    if not path.exists():
        pytest.skip(f"real dataset not available: {path}")
    return path


@pytest.fixture(scope="module")
def setup():
    cal, target = read_smr_point_measurements(_path("c_angles.txt"), _path("c_poses.txt"), joint_offset_deg=OFFSET_DEG)
    tests = [
        read_smr_point_measurements(_path("test_points.txt"), _path(f), joint_offset_deg=OFFSET_DEG)
        for f in ("re_test.txt", "test_poses.txt")
    ]
    T_tracker_user = frame_from_three_points(*np.loadtxt(_path("re_ref.txt")))
    arm = model_from_joint_axes(AXIS_POINTS, AXIS_DIRECTIONS, name="qkm_hl6")
    arm = arm.with_base(T_tracker_user @ arm.T_world_base)  # world = tracker
    smr_home = np.loadtxt(_path("re_smr.txt"))  # tracker frame, at model q = 0
    tools = apply(invert(chain_transform(arm, "world", "flange", np.zeros(6))), smr_home)
    return cal, target, tests, arm, tools, smr_home


def smr_positions(model, q, target, tools):
    """Predicted SMR positions ``(N, 3)``: flange pose at ``q`` applied to tool point ``tools[target]``."""
    T = chain_transform(model, "world", "flange", q)
    return np.einsum("nij,nj->ni", T[:, :3, :3], tools[target]) + T[:, :3, 3]


def fit_several_tool_points(arm, data, target, tools, *, rank_tol=1e-7):
    """Position-only identification with one tool point per target (SMR); returns (model, tools, residuals, free).

    Parameters are the arm and base of ``arm`` plus 3 coordinates per target; the free ones
    follow the package's keep order with the tool points first, using its analytic Jacobian.
    """
    n_arm = arm.n_parameters - 3
    K = tools.shape[0]
    ti = arm.index(["tool.x", "tool.y", "tool.z"])

    def unpack(x):
        return np.concatenate([x[:n_arm], np.zeros(3)]), x[n_arm:].reshape(K, 3)

    def residuals(x):
        p, tp = unpack(x)
        return (data.p_world - smr_positions(arm.with_parameters(p), data.q, target, tp)).ravel()

    def jacobian(x):
        p, tp = unpack(x)
        J = np.zeros((len(data), 3, n_arm + 3 * K))
        for k in range(K):
            rows = target == k
            pk = p.copy()
            pk[ti] = tp[k]
            Jk = identification_jacobian(arm, data.q[rows], parameters=pk)
            J[rows, :, :n_arm] = Jk[:, :, :n_arm]
            J[rows, :, n_arm + 3 * k : n_arm + 3 * k + 3] = Jk[:, :, ti]
        return -J.reshape(-1, n_arm + 3 * K)

    names = list(arm.parameter_names[:n_arm]) + [f"smr{k + 1}.{c}" for k in range(K) for c in "xyz"]
    x0 = np.concatenate([arm.parameters[:n_arm], tools.ravel()])
    Js, _ = scaled_columns(-jacobian(x0))
    sv = np.linalg.svd(Js, compute_uv=False)
    rank = int((sv > rank_tol * sv[0]).sum())
    order = names[n_arm:] + [n for n in default_keep_order(arm) if not n.startswith("tool.")]
    basis, kept = np.zeros((Js.shape[0], 0)), []
    for name in order:
        c = Js[:, names.index(name)]
        r = c - basis @ (basis.T @ c)
        r -= basis @ (basis.T @ r)
        if len(kept) < rank and np.linalg.norm(r) > np.sqrt(rank_tol) * 1e-3:  # as analyze_identifiability
            basis = np.column_stack([basis, r / np.linalg.norm(r)])
            kept.append(name)
    idx = np.array(sorted(names.index(n) for n in kept))

    def full(y):
        x = x0.copy()
        x[idx] = y
        return x

    sol = least_squares(
        lambda y: residuals(full(y)),
        x0[idx],
        jac=lambda y: jacobian(full(y))[:, idx],
        x_scale="jac",
        method="trf",
        xtol=1e-12,
        ftol=1e-12,
        gtol=1e-12,
    )
    p, tp = unpack(full(sol.x))
    return arm.with_parameters(p), tp, sol.fun.reshape(-1, 3), kept


def test_files(setup):
    cal, target, tests, _, _, smr_home = setup
    assert len(cal) == 46 and np.bincount(target).tolist() == [10, 15, 21]
    (t1, k1), (t2, k2) = tests
    assert len(t1) == 9 and np.array_equal(k1, k2)
    # two repeats of the 9 test points: measurement repeatability ~0.09 mm
    assert np.linalg.norm(t1.p_world - t2.p_world, axis=1).mean() == pytest.approx(0.088, abs=0.003)
    d = [np.linalg.norm(smr_home[i] - smr_home[j]) for i, j in ((0, 1), (0, 2), (1, 2))]
    np.testing.assert_allclose(d, [160.0, 160.1, 226.3], atol=0.05)


def test_poe_axes_convert_exactly(setup, rng):
    """model_from_joint_axes equals the product of exponentials of the nominal twists."""
    _, _, _, arm, tools, smr_home = setup
    q = rng.uniform(-np.pi, np.pi, (200, 6))
    T_tracker_user = frame_from_three_points(*np.loadtxt(_path("re_ref.txt")))
    points, dirs = apply(T_tracker_user, AXIS_POINTS), AXIS_DIRECTIONS @ T_tracker_user[:3, :3].T
    p = np.broadcast_to(smr_home[0], (200, 3)).copy()
    for i in range(5, -1, -1):  # p = exp(xi_1 q_1) ... exp(xi_6 q_6) p0
        p = Rotation.from_rotvec(dirs[i] * q[:, i, None]).apply(p - points[i]) + points[i]
    assert np.abs(smr_positions(arm, q, np.zeros(200, int), tools) - p).max() < 1e-9


def test_three_smr_calibration(setup):
    """33 parameters (27 + 2 x 3 extra tool coordinates) from 46 rows; test on the 9 test points."""
    cal, target, tests, arm, tools, _ = setup
    e0 = np.linalg.norm(smr_positions(arm, cal.q, target, tools) - cal.p_world, axis=1)
    assert 10.0 < e0.mean() < 30.0  # nominal POE in the user frame: measured 19.2 mm
    model, tp, res, free = fit_several_tool_points(arm, cal, target, tools)
    assert len(free) == 33
    assert np.linalg.norm(res, axis=1).mean() < 0.25  # in-sample, measured 0.207 mm
    for data, k in tests:
        e = np.linalg.norm(smr_positions(model, data.q, k, tp) - data.p_world, axis=1)
        assert e.mean() < 0.45  # measured 0.370 mm on both repeats (floor ~0.04-0.09 mm)
        assert e.max() < 0.8
    d = [np.linalg.norm(tp[i] - tp[j]) for i, j in ((0, 1), (0, 2), (1, 2))]
    np.testing.assert_allclose(d, [160.0, 160.1, 226.3], atol=0.5)


def test_one_smr_with_the_package(setup):
    """The package path today: SMR 3 alone (21 rows, 27 parameters), tested on its 4 test points."""
    cal, target, tests, arm, tools, _ = setup
    (test, k), _ = tests
    data = cal.subset(target == 2)
    split = np.array(["calibration"] * len(data))
    joined_q = np.concatenate([data.q, test.q[k == 2]])
    joined_p = np.concatenate([data.p_world, test.p_world[k == 2]])
    split = np.concatenate([split, ["validation"] * int((k == 2).sum())])
    run = calibrate(
        arm.with_tool(tools[2]), Measurements(joined_q, joined_p, source="qkm smr3"), rng=np.random.default_rng(0), split=split
    )
    assert len(run.result.free) == 27
    assert run.before_aligned.mean > 2.0  # nominal arm, base/SMR fitted: measured 2.75 mm
    assert run.after.mean < 0.9  # measured 0.66 mm: worse than 0.37 mm with all three SMRs


# ------------------------------------------------------------ the package's own 3-target fit (issue 8)
SMR_IDS = np.array(["smr1", "smr2", "smr3"])


def three_target_fit(setup, compliance=None):
    """identify_joint on the 46 rows with targets smr1..3 (robot ``tools:``), optionally joint compliances."""
    cal, target, _, arm, tools, _ = setup
    nominal = arm.with_targets({sid: tools[k] for k, sid in enumerate(SMR_IDS)})
    data = Measurements(cal.q, cal.p_world, target=SMR_IDS[target], source="qkm c_poses")
    return identify_joint(nominal, data, compliance=compliance)


def test_three_targets_geometric_with_the_package(setup):
    """The package's multi-target fit reproduces the helper above: 33 parameters, 0.37 mm on the test points."""
    cal, target, tests, arm, tools, _ = setup
    r = three_target_fit(setup)
    assert len(r.free) == 33 and r.identifiability.reason("tool.x").startswith("zero column")
    _, tp, res, _ = fit_several_tool_points(arm, cal, target, tools)
    np.testing.assert_allclose(np.linalg.norm(r.residuals, axis=1), np.linalg.norm(res, axis=1), atol=1e-6)
    assert 0.19 < np.linalg.norm(r.residuals, axis=1).mean() < 0.23  # measured 0.207 mm in-sample
    for data, k in tests:
        e = np.linalg.norm(tcp_position(r.model, data.q, target=SMR_IDS[k]) - data.p_world, axis=1)
        assert 0.33 < e.mean() < 0.41  # measured 0.370 / 0.370 mm on the two repeats
        assert 0.55 < e.max() < 0.80  # measured 0.62 / 0.72 mm


def test_three_targets_with_joint2_3_compliance(setup):
    """+ joint-2/3 gravity compliance (unit load at the flange): 0.37 -> 0.125 mm on the 9 test points."""
    _, _, tests, _, _, _ = setup
    r = three_target_fit(setup, compliance=(2, 3))
    assert len(r.free) == 35 and {"joint2.c", "joint3.c"} <= set(r.free) and r.model.load.is_unit_load
    assert 0.05 < np.linalg.norm(r.residuals, axis=1).mean() < 0.07  # measured 0.060 mm in-sample
    c2, c3 = r.model["joint2.c"], r.model["joint3.c"]
    # measured 160.8 ± 6.7 and 66.2 ± 18.6 µrad/(N·m) (24 σ and 3.6 σ from zero)
    assert 1.3e-4 < c2 < 1.9e-4 and 4e-5 < c3 < 9e-5
    assert c2 > 15 * r.std_of("joint2.c") and c3 > 2.5 * r.std_of("joint3.c")
    means = []
    for data, k in tests:
        e = np.linalg.norm(tcp_position(r.model, data.q, target=SMR_IDS[k]) - data.p_world, axis=1)
        means.append(e.mean())
        assert 0.18 < e.max() < 0.26  # measured 0.220 / 0.228 mm
    assert 0.11 < means[0] < 0.14 and 0.11 < means[1] < 0.145  # measured 0.125 / 0.129 mm (literature ~0.13)
    geometric = three_target_fit(setup)
    assert geometric.rms_mm > 3 * r.rms_mm


def test_three_targets_through_calibrate(setup):
    """The CLI path (calibrate with a target column): test points as the validation split."""
    cal, target, tests, arm, tools, _ = setup
    (test, k), _ = tests
    nominal = arm.with_targets({sid: tools[i] for i, sid in enumerate(SMR_IDS)})
    data = Measurements(
        np.concatenate([cal.q, test.q]),
        np.concatenate([cal.p_world, test.p_world]),
        target=SMR_IDS[np.concatenate([target, k])],
        source="qkm",
    )
    split = np.array(["calibration"] * len(cal) + ["validation"] * len(test))
    runs = {c: calibrate(nominal, data, rng=np.random.default_rng(0), split=split, compliance=c) for c in (None, (2, 3))}
    assert 0.33 < runs[None].after.mean < 0.41  # measured 0.370 mm
    assert 0.11 < runs[(2, 3)].after.mean < 0.14  # measured 0.125 mm
    assert 0.04 < runs[(2, 3)].predicted_after_mm.mean() < runs[(2, 3)].after.mean
