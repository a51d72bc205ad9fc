"""Universal Robots: nominal DH tables, URDF-form kinematics and real factory calibrations.

Datasets (see shared/datasets/PROVENANCE.md): ``ur_nominal_default_kinematics`` (UR's
default_kinematics.yaml for 9 models), ``ur_factory_calibration`` (4 factory DH-delta sets,
2 URSim FK vectors, 15 per-robot calibrations in URDF form). Skipped without ../shared.
"""

from pathlib import Path

import numpy as np
import pytest
import yaml

from aimmcal.errors import DataError
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import identify_joint
from aimmcal.io.importers import check_joint_origins, read_ur_joint_origins
from aimmcal.kinematics import forward_kinematics, tcp_position
from aimmcal.kinematics.conventions import convert_convention, model_from_dh_table, model_from_joint_origins, ur_dh_rows

DATASETS = Path(__file__).resolve().parents[3] / "shared" / "datasets"
NOMINAL_DIR = DATASETS / "ur_nominal_default_kinematics"
FACTORY_DIR = DATASETS / "ur_factory_calibration"
UR_MODELS = ("ur3", "ur3e", "ur5", "ur5e", "ur10", "ur10e", "ur16e", "ur20", "ur30")
URDF_FILES = sorted(p.name for p in (FACTORY_DIR / "urdf_form").glob("*.yaml")) if FACTORY_DIR.exists() else []
FLIPPED = "ur5e_brenhertel_pearl.yaml"  # PROVENANCE: forearm / wrist_1 carry a pi flip
SET_IDS = ("ur10_A_ur_calibration_test", "urX_B_ur_calibration_test", "ur10e_C_real_robot_algorithm_rst", "ur3_sn2017332424")

#: UR's published DH (universal-robots.com DH page, quoted in PROVENANCE): d1, a2, a3, d4, d5, d6 in m.
PUBLISHED = {
    "ur3e": (0.15185, -0.24355, -0.2132, 0.13105, 0.08535, 0.0921),
    "ur5e": (0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996),
    "ur10e": (0.1807, -0.6127, -0.57155, 0.17415, 0.11985, 0.11655),
    "ur20": (0.2363, -0.8620, -0.7287, 0.2010, 0.1593, 0.1543),
}
ALPHA = (1.570796327, 0.0, 0.0, 1.570796327, -1.570796327, 0.0)  # as UR's controller stores pi/2
TOOL = np.array([30.0, -20.0, 120.0])  # a TCP off the joint-6 axis (mm)


def _path(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"real dataset not available: {path}")
    return path


@pytest.fixture(scope="module")
def delta_file():
    return yaml.safe_load(_path(FACTORY_DIR / "ur_dh_calibration_delta_sets.yaml").read_text())


def ur_dh_model(nominal, delta=None, *, tool=(0.0,) * 6):
    deltas = None if delta is None else {k: v for k, v in delta.items() if k.startswith("delta_")}
    rows = ur_dh_rows(nominal["a"], nominal["d"], nominal["alpha"], nominal.get("theta"), delta=deltas)
    return model_from_dh_table(rows, convention="dh", tool=tool, name="ur")


def urdf_chain(origins, q):
    """Independent URDF evaluation: ``Π_i O_i · Rz(q_i)``, ``(N, 4, 4)`` (mm)."""
    T = np.broadcast_to(np.eye(4), q.shape[:-1] + (4, 4))
    for i in range(origins.shape[0]):
        c, s = np.cos(q[..., i]), np.sin(q[..., i])
        Rz = np.zeros(q.shape[:-1] + (4, 4))
        Rz[..., 0, 0], Rz[..., 0, 1], Rz[..., 1, 0], Rz[..., 1, 1] = c, -s, s, c
        Rz[..., 2, 2] = Rz[..., 3, 3] = 1.0
        T = T @ origins[i] @ Rz
    return T


def noise_free(T_world_flange, tool=TOOL):
    return np.einsum("nij,j->ni", T_world_flange[:, :3, :3], tool) + T_world_flange[:, :3, 3]


# ------------------------------------------------------------------------------- nominal kinematics
def test_ursim_forward_kinematics_vectors(delta_file):
    """Nominal UR10 DH with alpha = 1.570796327 reproduces URSim's flange positions (< 1e-12 m)."""
    model = ur_dh_model(delta_file["nominal"]["ur10"])
    for case in delta_file["fk_reference_vectors"]["cases"]:
        p = tcp_position(model, np.array(case["q"])) / 1000.0
        np.testing.assert_allclose(p, case["p"], rtol=0, atol=1e-12)
    nom = delta_file["nominal"]["ur10"]
    a2, a3, d1, d4, d5, d6 = nom["a"][1], nom["a"][2], nom["d"][0], nom["d"][3], nom["d"][4], nom["d"][5]
    np.testing.assert_allclose(tcp_position(model, np.zeros(6)) / 1000, [a2 + a3, -(d4 + d6), d1 - d5], atol=1e-12)
    q = [np.pi / 2, -np.pi / 4, np.pi / 2, -np.pi / 4, 0, 0]
    expected = [d4 + d6, (a2 + a3) / np.sqrt(2), d1 - a2 / np.sqrt(2) + a3 / np.sqrt(2) - d5]
    np.testing.assert_allclose(tcp_position(model, q) / 1000, expected, atol=1e-9)  # alpha is not exactly pi/2


@pytest.mark.parametrize("name", UR_MODELS)
def test_default_kinematics_convert_exactly_and_match_published_dh(name, rng):
    origins = read_ur_joint_origins(_path(NOMINAL_DIR / f"{name}_default_kinematics.yaml"))
    model = model_from_joint_origins(origins, tool=np.eye(4), name=name)
    q = rng.uniform(-2 * np.pi, 2 * np.pi, (1000, 6))
    T_urdf = urdf_chain(origins, q)
    T = forward_kinematics(model, q)
    assert np.abs(T[..., :3, 3] - T_urdf[..., :3, 3]).max() < 1e-9  # mm
    assert np.abs(T[..., :3, :3] - T_urdf[..., :3, :3]).max() < 1e-12
    # the conversion lands on UR's own DH table: flange = DH frame 6, no tool remainder, no beta
    assert np.abs([model[n] for n in model.tool_parameter_names]).max() < 1e-7
    assert max(abs(model[f"joint{j}.beta"]) for j in range(1, 7)) < 1e-9
    np.testing.assert_allclose([model[f"joint{j}.alpha"] for j in range(1, 7)], ALPHA, atol=1e-9)
    if name in PUBLISHED:
        d1, a2, a3, d4, d5, d6 = PUBLISHED[name]
        got = [model["joint1.d"], model["joint2.a"], model["joint3.a"], model["joint4.d"], model["joint5.d"], model["joint6.d"]]
        np.testing.assert_allclose(got, np.array([d1, a2, a3, d4, d5, d6]) * 1000, atol=1e-6)
        dh = model_from_dh_table(
            [
                {"theta": 0, "d": d, "a": a, "alpha": al}
                for d, a, al in zip((d1, 0, 0, d4, d5, d6), (0, a2, a3, 0, 0, 0), ALPHA, strict=True)
            ],
            convention="dh",
            length_scale=1000.0,
            tool=(0.0,) * 6,
        )
        assert np.abs(forward_kinematics(dh, q)[..., :3, 3] - T_urdf[..., :3, 3]).max() < 1e-9  # 1e-12 m


# ------------------------------------------------------------------------------- factory DH deltas
@pytest.mark.parametrize("set_id", SET_IDS)
def test_factory_dh_deltas_convert_exactly_to_hayati(set_id, delta_file, rng):
    """nominal+delta (hundreds of metres of d on axes 2-4) -> Hayati with small d and beta, same FK."""
    s = next(x for x in delta_file["sets"] if x["id"] == set_id)
    actual = ur_dh_model(delta_file["nominal"][s["nominal"]], s)
    hayati = convert_convention(actual, "hayati")
    q = rng.uniform(-2 * np.pi, 2 * np.pi, (1000, 6))
    T0, T1 = forward_kinematics(actual, q), forward_kinematics(hayati, q)
    assert np.abs(T0[..., :3, 3] - T1[..., :3, 3]).max() < 1e-6  # mm, i.e. 1e-9 m
    assert np.abs(T0[..., :3, :3] - T1[..., :3, :3]).max() < 1e-9
    lengths = [abs(v) for n, v in hayati.as_dict().items() if n.split(".")[1] in ("d", "a")]
    assert max(abs(actual[f"joint{j}.d"]) for j in (2, 3, 4)) > 800.0
    assert max(lengths) < 650.0
    assert hayati["joint2.d"] == 0.0 and hayati["joint3.d"] == 0.0
    assert 1e-5 < max(abs(hayati["joint2.beta"]), abs(hayati["joint3.beta"])) < 3e-3
    assert np.abs([hayati[n] for n in hayati.tool_parameter_names]).max() < 1e-6  # flange kept


@pytest.mark.parametrize("set_id", SET_IDS)
def test_factory_robot_identified_from_nominal(set_id, delta_file, rng):
    """Noise-free TCP of the factory-calibrated robot; identify a Hayati model from nominal."""
    s = next(x for x in delta_file["sets"] if x["id"] == set_id)
    actual = ur_dh_model(delta_file["nominal"][s["nominal"]], s, tool=tuple(TOOL))
    q_cal = rng.uniform(-np.pi, np.pi, (60, 6))
    q_val = rng.uniform(-np.pi, np.pi, (300, 6))
    data = Measurements(q_cal, tcp_position(actual, q_cal), source=set_id)
    # nominal tool deliberately off the joint-6 axis (a start tool on the axis hides joint5.theta/alpha)
    nominal = convert_convention(ur_dh_model(delta_file["nominal"][s["nominal"]], tool=tuple(0.9 * TOOL)), "hayati")
    result = identify_joint(nominal, data)
    assert len(result.free) == 27
    assert {"joint2.beta", "joint3.beta"} <= set(result.free)
    assert result.rms_mm < 1e-6
    err = np.linalg.norm(tcp_position(result.model, q_val) - tcp_position(actual, q_val), axis=1)
    assert err.max() < 0.01
    # standard DH has no small-parameter form for the tilted parallel axes: it stalls far above zero
    dh_result = identify_joint(ur_dh_model(delta_file["nominal"][s["nominal"]], tool=tuple(0.9 * TOOL)), data)
    assert dh_result.rms_mm > 1e-3


# ------------------------------------------------------------------------------- URDF-form robots
@pytest.mark.parametrize("filename", [f for f in URDF_FILES if f != FLIPPED])
def test_urdf_calibrated_robot(filename, rng):
    """Real factory calibration in URDF form: exact conversion, and identification from nominal."""
    origins = read_ur_joint_origins(FACTORY_DIR / "urdf_form" / filename)
    nominal_origins = read_ur_joint_origins(_path(NOMINAL_DIR / f"{filename.split('_')[0]}_default_kinematics.yaml"))
    check_joint_origins(origins, nominal_origins, source=filename)
    q_cal = rng.uniform(-np.pi, np.pi, (60, 6))
    q_val = rng.uniform(-np.pi, np.pi, (300, 6))
    T_val = urdf_chain(origins, q_val)
    actual = model_from_joint_origins(origins, tool=np.eye(4))
    T = forward_kinematics(actual, q_val)
    assert np.abs(T[..., :3, 3] - T_val[..., :3, 3]).max() < 1e-6
    assert np.abs(T[..., :3, :3] - T_val[..., :3, :3]).max() < 1e-9
    p_val = noise_free(T_val)
    nominal_gap = np.linalg.norm(noise_free(urdf_chain(nominal_origins, q_val)) - p_val, axis=1).mean()
    assert 0.4 < nominal_gap < 4.0  # real factory corrections: 0.6-3.1 mm mean
    nominal = model_from_joint_origins(nominal_origins, tool=0.9 * TOOL)
    result = identify_joint(nominal, Measurements(q_cal, noise_free(urdf_chain(origins, q_cal)), source=filename))
    assert result.rms_mm < 1e-6
    assert np.linalg.norm(tcp_position(result.model, q_val) - p_val, axis=1).max() < 0.01


def test_urdf_file_with_pi_flip_is_refused():
    origins = read_ur_joint_origins(_path(FACTORY_DIR / "urdf_form" / FLIPPED))
    nominal = read_ur_joint_origins(_path(NOMINAL_DIR / "ur5e_default_kinematics.yaml"))
    with pytest.raises(DataError, match=r"forearm: origin rotation differs from nominal by 180.0 deg \(a π flip\)"):
        check_joint_origins(origins, nominal, source=FLIPPED)
    q = np.random.default_rng(7).uniform(-np.pi, np.pi, (200, 6))
    gap = np.linalg.norm(noise_free(urdf_chain(origins, q)) - noise_free(urdf_chain(nominal, q)), axis=1).mean()
    assert gap > 100.0
    # PROVENANCE: +pi on the forearm yaw and -pi on the wrist_1 yaw undo it (0.83 mm from nominal)
    fixed = origins.copy()
    for k, sign in ((2, 1.0), (3, -1.0)):
        c, s = np.cos(sign * np.pi), np.sin(sign * np.pi)
        Rz = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
        fixed[k] = fixed[k].copy()
        fixed[k, :3, :3] = Rz[:3, :3] @ fixed[k, :3, :3]
    check_joint_origins(fixed, nominal, source=FLIPPED)
    gap = np.linalg.norm(noise_free(urdf_chain(fixed, q)) - noise_free(urdf_chain(nominal, q)), axis=1).mean()
    assert gap < 1.5
