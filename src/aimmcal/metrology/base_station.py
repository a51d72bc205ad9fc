"""Base-station measurement: readings -> sphere centres -> target pose -> TCP in the world (paper IV.A-B).

From the laser-displacement readings of a station (:mod:`aimmcal.metrology.station_model`
describes the fixture; :mod:`aimmcal.simulation.stations` simulates them): each sphere centre (least squares on the known
radius), then ``T_station_target`` (rigid fit of the centres to the known layout, eq. (6)
machinery), then the TCP ``p_world = T_world_station T_station_target p_target_tcp``. The station
frame in the world comes from >= 3 SMRs on the fixture measured by the tracker network
(:func:`locate_station`).

The covariance of the TCP has one term per independent error source: the station pose (the
network and the SMR nests' certificate), the sensor noise, and — when the station and target
carry a certificate uncertainty — the sensor beams' and the target spheres' geometry.

This module re-exports the fixture model (:class:`BaseStation`, :func:`design_base_station`,
:func:`measurable`, ...) so ``aimmcal.metrology.base_station`` keeps serving both; nothing here
draws or simulates the truth (that is :mod:`aimmcal.simulation.stations`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from aimmcal._threads import single_blas_thread
from aimmcal.errors import DataError, IdentificationError
from aimmcal.metrology._minpack import lm
from aimmcal.metrology.station_model import (
    EXPANSION_PER_K,
    LDS_SIGMA_MM,
    SPHERE_RADIUS_TOLERANCE_MM,
    STATION_TOLERANCE_MM,
    TARGET_TOLERANCE_MM,
    BaseStation,
    Measurability,
    MeasurableVolume,
    SensorReadings,
    SphereTarget,
    certified_station,
    certified_target,
    design_base_station,
    measurable,
    measurable_mask,
    measurable_volume,
    predict_readings,
)
from aimmcal.metrology.transfer import PointSet, UncertainPose, station_transfer
from aimmcal.result import Result
from aimmcal.transforms import Array, skew

__all__ = [
    "EXPANSION_PER_K",
    "LDS_SIGMA_MM",
    "SPHERE_RADIUS_TOLERANCE_MM",
    "STATION_TOLERANCE_MM",
    "TARGET_TOLERANCE_MM",
    "BaseStation",
    "Measurability",
    "MeasurableVolume",
    "SensorReadings",
    "SphereFit",
    "SphereTarget",
    "TargetPose",
    "TcpMeasurement",
    "certified_station",
    "certified_target",
    "design_base_station",
    "fit_sphere_centres",
    "locate_station",
    "locate_target",
    "measurable",
    "measurable_mask",
    "measurable_volume",
    "measure_tcp",
    "predict_readings",
    "tcp_reading_jacobian",
]


def _align(station: BaseStation, readings: SensorReadings) -> tuple[Array, np.ndarray]:
    src = f"sensor readings {readings.station}"
    if readings.station != station.name:
        raise DataError(f"readings are for station {readings.station!r}, not {station.name!r}", source=src)
    lookup = {s: i for i, s in enumerate(readings.sensor_ids)}
    missing = [s for s in station.sensor_ids if s not in lookup]
    extra = [s for s in readings.sensor_ids if s not in set(station.sensor_ids)]
    if missing or extra:
        raise DataError(f"sensor ids do not match the station: missing {missing[:4]}, unknown {extra[:4]}", source=src)
    idx = np.array([lookup[s] for s in station.sensor_ids])
    return readings.distance[idx], readings.valid[idx]


@dataclass(frozen=True)
class SphereFit(Result):
    """Sphere centres from one set of readings (station frame).

    ``success`` is True when every sphere was measured; ``status`` is ``"all_measured"``,
    ``"partly_measured"`` or ``"not_measured"`` and ``message`` joins the per-sphere reasons of
    the spheres not measured (``"ok"`` when all were).

    Attributes
    ----------
    measured : (q,) bool array
        Spheres with all their sensors reading in range.
    centres : (q, 3) array
        Centres (mm); NaN rows for spheres not measured (never to be used as numbers).
    covariances : (q, 3, 3) array
        Covariance (mm^2) from the sensor sigmas; NaN for spheres not measured.
    residuals : (k,) array
        Reading minus predicted reading (mm) for the used sensors, NaN otherwise.
    reasons : tuple of str
        Per sphere ``"ok"`` or why not.
    reading_jacobian : (q, 3, k) array or None
        ``d c_j / d d_k`` at the solution (mm/mm): how each centre moves with each reading
        (zero for the sensors of other spheres, NaN rows for spheres not measured).
    gradients : (k, 3) array or None
        ``d s_k / d c`` of each used sensor's reading at the solution (``n / (u . n)``), NaN for
        unused sensors.
    reading_along : (k,) array or None
        The fitted reading ``s_k`` along the beam (mm), NaN for unused sensors.
    """

    measured: np.ndarray
    centres: Array
    covariances: Array
    residuals: Array
    reasons: tuple[str, ...]
    reading_jacobian: Array | None = None
    gradients: Array | None = None
    reading_along: Array | None = None

    @property
    def success(self) -> bool:
        return bool(np.all(self.measured))

    @property
    def status(self) -> str:
        if self.success:
            return "all_measured"
        return "partly_measured" if np.any(self.measured) else "not_measured"

    @property
    def message(self) -> str:
        return "; ".join(r for r in self.reasons if r != "ok") or "ok"


def _sphere_reasons(station: BaseStation, d: Array, valid: np.ndarray, q: int) -> tuple[np.ndarray, list[str]]:
    """Which of the ``q`` spheres are measured (>= 3 sensors aimed at it, all reading in range)
    and per sphere ``"ok"`` or why not (the first sensor that failed)."""
    si = station.sphere_index
    in_range = valid & (d >= station.range_min) & (d <= station.range_max)
    reasons = []
    measured = np.zeros(q, bool)
    for j in range(q):
        mine = np.flatnonzero(si == j)
        bad = mine[~in_range[mine]]
        if mine.size < 3:
            reasons.append(f"sphere {j + 1}: only {mine.size} sensors aimed at it")
        elif bad.size:
            i = int(bad[0])
            if not valid[i]:
                reasons.append(f"sphere {j + 1}: sensor {station.sensor_ids[i]} out of range (no reading)")
            else:
                reasons.append(
                    f"sphere {j + 1}: sensor {station.sensor_ids[i]} reading {d[i]:.3f} mm outside "
                    f"[{station.range_min[i]:g}, {station.range_max[i]:g}] mm"
                )
        else:
            reasons.append("ok")
            measured[j] = True
    return measured, reasons


@dataclass(frozen=True)
class _SphereObjective:
    """Readings of the used sensors against spheres of known radius: residuals and Jacobian.

    Sensor ``i`` (origin ``o_i``, direction ``u_i``, sigma ``s_i``) reads ``dk_i`` on the sphere of
    radius ``r_i`` whose centre is block ``cj_i`` of ``x`` (``(n_spheres, 3)`` flattened).
    """

    o: Array
    u: Array
    s: Array
    r: Array
    dk: Array
    cj: np.ndarray

    def readings(self, x: Array) -> tuple[Array, Array]:
        """Predicted readings ``s_k(c) = u.(c - o) - sqrt(r^2 - |(c - o) x u|^2)`` and their
        gradients ``d s_k / d c = n_k / (u . n_k)`` (``n_k`` the outward normal at the hit point)."""
        o, u, r = self.o, self.u, self.r
        c = x.reshape(-1, 3)[self.cj]
        w = c - o
        along = np.einsum("ij,ij->i", w, u)
        perp = w - along[:, None] * u
        root = np.sqrt(np.clip(r**2 - (perp**2).sum(axis=1), (0.05 * r) ** 2, None))
        pred = along - root
        hit = o + pred[:, None] * u
        n = (hit - c) / r[:, None]
        grad = n / np.einsum("ij,ij->i", u, n)[:, None]
        return pred, grad

    def residuals(self, x: Array) -> Array:
        return (self.dk - self.readings(x)[0]) / self.s

    def jacobian(self, x: Array) -> Array:
        J = np.zeros((self.dk.size, x.size))
        g = -self.readings(x)[1] / self.s[:, None]
        J[np.arange(self.dk.size)[:, None], 3 * self.cj[:, None] + np.arange(3)] = g
        return J


def _centre_covariances(J: Array, spheres: np.ndarray) -> Array:
    """``(N_j)^-1`` ``(ns, 3, 3)`` per measured sphere from its columns of ``J``; a sphere whose
    beams leave its centre undetermined raises :class:`IdentificationError`."""
    blocks = np.stack([J[:, 3 * i : 3 * i + 3] for i in range(spheres.size)])  # (ns, m, 3)
    N = np.einsum("smi,smj->sij", blocks, blocks)
    ev = np.linalg.eigvalsh(N)
    if (ev[:, 0] <= 1e-12 * ev[:, 2]).any():
        j = int(spheres[np.argmax(ev[:, 0] <= 1e-12 * ev[:, 2])])
        raise IdentificationError(f"sphere {j + 1}: centre undetermined by its sensors (degenerate beams)")
    return np.linalg.inv(N)


def fit_sphere_centres(station: BaseStation, target: SphereTarget, readings: SensorReadings, *, max_nfev: int = 50) -> SphereFit:
    """Least-squares sphere centres of known radius from displacement readings.

    For sensor k on sphere j the predicted reading is the first intersection of its beam with the
    sphere: ``s_k(c) = u.(c - o) - sqrt(r^2 - |(c - o) x u|^2)``, with
    ``d s_k / d c = n_k / (u . n_k)`` (``n_k`` the outward normal at the hit point). The residuals
    ``(d_k - s_k(c_j)) / sigma_k`` of all measured spheres are solved in one ``least_squares`` call;
    the start is ``o + (d + r) u`` averaged over the sphere's sensors.
    """
    d, valid = _align(station, readings)
    q = target.centres.shape[0]
    si = station.sphere_index
    k = d.size
    measured, reasons = _sphere_reasons(station, d, valid, q)
    centres = np.full((q, 3), np.nan)
    covs = np.full((q, 3, 3), np.nan)
    resid = np.full(k, np.nan)
    use = measured[si]
    if not measured.any():
        return SphereFit(measured, centres, covs, resid, tuple(reasons))
    spheres = np.flatnonzero(measured)
    col = np.full(q, -1)
    col[spheres] = np.arange(spheres.size)
    obj = _SphereObjective(
        station.origins[use], station.directions[use], station.sigma[use], target.radii[si[use]], d[use], col[si[use]]
    )
    c0 = np.zeros((spheres.size, 3))
    np.add.at(c0, obj.cj, obj.o + (obj.dk + obj.r)[:, None] * obj.u)
    c0 /= np.bincount(obj.cj, minlength=spheres.size)[:, None]
    with single_blas_thread():
        res = lm(obj.residuals, c0.ravel(), obj.jacobian, xtol=1e-14, ftol=1e-14, max_nfev=max_nfev)
        res.require(source="sphere-centre fit did not converge")
        C = _centre_covariances(obj.jacobian(res.x), spheres)
    centres[spheres] = res.x.reshape(-1, 3)
    covs[spheres] = C
    pred, grad = obj.readings(res.x)
    resid[use] = obj.dk - pred
    # d c / d d = (G^T W G)^-1 G^T W per sphere, with G the reading gradients and W = 1/sigma^2
    H = np.full((q, 3, k), np.nan)
    H[spheres] = 0.0
    used = np.flatnonzero(use)
    H[si[used], :, used] = np.einsum("nij,nj->ni", C[obj.cj], grad / obj.s[:, None] ** 2)
    g_all = np.full((k, 3), np.nan)
    g_all[used] = grad
    s_all = np.full(k, np.nan)
    s_all[used] = pred
    return SphereFit(measured, centres, covs, resid, tuple(reasons), H, g_all, s_all)


@dataclass(frozen=True)
class TargetPose(Result):
    """Result of :func:`locate_target`.

    Attributes
    ----------
    success : bool
        The target pose was measured.
    message : str
        ``"measurable"`` or why not (``"3 of 4 spheres measured, need 4: ..."``).
    pose : UncertainPose or None
        ``T_station_target`` with its 6x6 covariance (None when not measurable).
    spheres : SphereFit
        The free per-sphere fit (each centre from its own three readings only).
    sigma0 : float
        Consistency of the measured centres with the rigid sphere layout (~1 expected; NaN if
        not measurable or exactly determined).
    centres : (q, 3) array or None
        All sphere centres *adjusted to the known layout*, ``T_station_target @ c_j`` (mm), from all
        measured spheres' readings together; None when not measurable.
    centre_covariances : (q, 3, 3) array or None
        Their covariances from the pose covariance (mm^2, first order; each centre separately).
    """

    success: bool
    message: str
    pose: UncertainPose | None
    spheres: SphereFit
    sigma0: float
    centres: Array | None = None
    centre_covariances: Array | None = None

    @property
    def status(self) -> str:
        """``"measurable"`` or ``"not_measurable"``."""
        return "measurable" if self.success else "not_measurable"


def locate_target(
    station: BaseStation, target: SphereTarget, readings: SensorReadings, *, min_spheres: int | None = None
) -> TargetPose:
    """``T_station_target`` from one set of readings, or an explicit *not measurable*.

    Sphere centres by :func:`fit_sphere_centres`, then the weighted rigid fit of the measured
    centres to the target's known layout (:func:`aimmcal.metrology.transfer.station_transfer`,
    centres' covariances as weights). ``min_spheres`` as in :func:`measurable`.

    With three sensors per sphere each free centre is exactly determined by its own three
    readings; the fitted pose uses all of them (12 readings for 6 unknowns with four spheres), so
    the layout-adjusted centres ``TargetPose.centres`` are more precise than the free ones
    (``TargetPose.spheres.centres``; about 2.5 vs 3.7 um 3D rms at 2 um sensor noise).
    """
    q = target.centres.shape[0]
    need = q if min_spheres is None else int(min_spheres)
    if not 3 <= need <= q:
        raise DataError(f"min_spheres must be in [3, {q}], got {need}", source="locate_target")
    fit = fit_sphere_centres(station, target, readings)
    ok = np.flatnonzero(fit.measured)
    if ok.size < need:
        bad = [r for r in fit.reasons if r != "ok"]
        return TargetPose(False, f"{ok.size} of {q} spheres measured, need {need}: {bad[0]}", None, fit, float("nan"))
    ids = tuple(f"sphere{j + 1}" for j in ok)
    a = PointSet(ids, fit.centres[ok], fit.covariances[ok], "station")
    b = PointSet(ids, target.centres[ok], None, "target")
    tr = station_transfer(a, b)
    centres, covs = tr.pose.transform_points(target.centres)
    return TargetPose(True, "measurable", tr.pose, fit, tr.sigma0, centres, covs)


def locate_station(station: BaseStation, smr_world: PointSet, *, joint_covariance: ArrayLike | None = None) -> UncertainPose:
    """``T_world_station`` from the station's SMRs measured in the world by the tracker network.

    Parameters
    ----------
    station : BaseStation
        Provides the SMR ids and their certified positions in the station frame.
    smr_world : PointSet
        The SMRs measured in the world frame (mm), with covariances; must contain every id in
        ``station.smr_ids`` (extra points are ignored).
    joint_covariance : (3s, 3s) array_like, optional
        Full covariance of the SMRs in ``station.smr_ids`` order (they are correlated through the
        tracker positions); propagated by the sandwich rule.

    With ``station.certificate_sigma_mm > 0`` the certified nest positions carry that
    uncertainty (each axis), in the weights and in the covariance of ``T_world_station``.

    Returns
    -------
    UncertainPose
        ``T_world_station`` and its covariance (rad, mm; perturbation in the world frame).
    """
    world = smr_world.select(list(station.smr_ids))
    if world.covariances is None:
        raise DataError("the SMRs' world covariances are needed for T_world_station's uncertainty", source="locate_station")
    s = station.certificate_sigma_mm
    cert = np.broadcast_to(np.eye(3) * s**2, station.smr_positions.shape + (3,)).copy() if s > 0 else None
    local = PointSet(station.smr_ids, station.smr_positions, cert, f"station {station.name}")
    joint_b = None
    if cert is not None and joint_covariance is not None:  # the sandwich rule then needs both sides
        joint_b = np.eye(3 * len(station.smr_ids)) * s**2
    tr = station_transfer(world, local, joint_covariance_a=joint_covariance, joint_covariance_b=joint_b)
    return tr.pose


@dataclass(frozen=True)
class TcpMeasurement(Result):
    """The TCP in the world from one set of base-station readings, or *not measurable*.

    Attributes
    ----------
    success : bool
        The TCP was measured.
    message : str
        ``"measurable"`` or why not (the target pose's message).
    p_world : (3,) array or None
        TCP position in the world (mm).
    covariance : (3, 3) array or None
        Its covariance (mm^2) = the sum of ``contributions``.
    contributions : dict str -> (3, 3) array, or None
        World-frame covariances (mm^2) of the independent error sources:
        ``"station_pose"`` (uncertainty of ``T_world_station``: network and SMR-nest certificate;
        shared by all measurements at the station), ``"sensor_readings"`` (the displacement
        sensors' noise; independent per measurement), ``"station_geometry"`` (the certificate
        uncertainty of the station's sensor beams; systematic per station) and
        ``"target_geometry"`` (the certificate uncertainty of the target's sphere centres and
        radii; systematic over every measurement of that target). The last two are zero when the
        station/target carry no certificate sigma.
    T_world_tcp : (4, 4) array or None
    target : TargetPose
        The station-frame result (pose, sphere centres, reasons).
    """

    success: bool
    message: str
    p_world: Array | None
    covariance: Array | None
    contributions: dict[str, Array] | None
    T_world_tcp: Array | None
    target: TargetPose

    @property
    def status(self) -> str:
        """``"measurable"`` or ``"not_measurable"``."""
        return "measurable" if self.success else "not_measurable"


def measure_tcp(
    station: BaseStation,
    target: SphereTarget,
    T_world_station: UncertainPose,
    readings: SensorReadings,
    *,
    min_spheres: int | None = None,
) -> TcpMeasurement:
    """One set of station readings -> TCP in the world with its 3x3 covariance, or *not measurable*.

    ``p_world = T_world_station T_station_target p_target_tcp`` (the paper's eq. (2) right-hand
    side), first-order covariance with the two poses independent:
    ``C = J_ws C_ws J_ws^T + R_ws (J_st C_st J_st^T) R_ws^T``.

    This is the workshop entry point (b). A not-measurable result carries ``None`` values and the
    reason (e.g. ``"3 of 4 spheres measured, need 4: sphere 2: sensor U2.S1 out of range"``).
    """
    tp = locate_target(station, target, readings, min_spheres=min_spheres)
    if not tp.success or tp.pose is None:
        return TcpMeasurement(False, tp.message, None, None, None, None, tp)
    p_target = target.T_target_tcp[:3, 3]
    p_station, C_read = tp.pose.transform_points(p_target)
    p_world, C_pose = T_world_station.transform_points(p_station)
    R = T_world_station.T[:3, :3]
    C_read_w = R @ C_read @ R.T
    C_sg, C_tg = _geometry_covariances(station, target, tp)
    contrib = {
        "station_pose": C_pose,
        "sensor_readings": C_read_w,
        "station_geometry": R @ C_sg @ R.T,
        "target_geometry": R @ C_tg @ R.T,
    }
    return TcpMeasurement(
        True,
        "measurable",
        p_world,
        sum(contrib.values()),
        contrib,
        T_world_station.T @ tp.pose.T @ target.T_target_tcp,
        tp,
    )


def tcp_reading_jacobian(target: SphereTarget, tp: TargetPose) -> tuple[Array, Array]:
    """First-order sensitivities of the TCP in the *station* frame (mm/mm).

    Returns ``(D, A)``: ``D (3, k)`` = ``d p_station / d d_k`` for every sensor reading (zero for
    unused sensors) and ``A (q, 3, 3)`` = ``d p_station / d c_j`` for each measured sphere centre
    (zero for the others). With ``c_j = R a_j + t`` fitted by the weights ``W_j = C_j^-1`` of the
    free centres: ``d xi = N^-1 sum_j B_j^T W_j d c_j``, ``B_j = [-[R a_j]x, I]``, ``N = sum B_j^T W_j B_j``
    and ``d p = [-[R p_tcp]x, I] d xi``; ``D = sum_j A_j (d c_j / d d)``.
    """
    fit = tp.spheres
    if tp.pose is None or fit.reading_jacobian is None:
        raise DataError("the target pose is not measurable: no sensitivities", source="tcp_reading_jacobian")
    ok = np.flatnonzero(fit.measured)
    R = tp.pose.T[:3, :3]
    q = target.centres.shape[0]

    def B(x: Array) -> Array:
        return np.concatenate([-skew(x), np.broadcast_to(np.eye(3), x.shape[:-1] + (3, 3))], axis=-1)

    Bj = B(target.centres[ok] @ R.T)  # (n, 3, 6)
    Wj = np.linalg.inv(fit.covariances[ok])
    BW = np.einsum("nji,njk->nik", Bj, Wj)  # (n, 6, 3) = B_j^T W_j
    N = np.einsum("nij,njk->ik", BW, Bj)
    Bp = B(R @ target.T_target_tcp[:3, 3])
    A = np.zeros((q, 3, 3))
    A[ok] = np.einsum("ij,jk,nkl->nil", Bp, np.linalg.inv(N), BW)
    D = np.einsum("nij,njk->ik", A[ok], fit.reading_jacobian[ok])
    return D, A


def _geometry_covariances(station: BaseStation, target: SphereTarget, tp: TargetPose) -> tuple[Array, Array]:
    """Station-frame TCP covariances (mm^2) from the station's and the target's certificate sigmas."""
    so, su = station.certificate_sigma_mm, station.certificate_sigma_rad
    sa, sr = target.certificate_sigma_mm, target.radius_sigma_mm
    if so == su == sa == sr == 0:
        return np.zeros((3, 3)), np.zeros((3, 3))
    D, A = tcp_reading_jacobian(target, tp)
    fit = tp.spheres
    used = np.isfinite(fit.reading_along)
    g = np.where(used[:, None], fit.gradients, 0.0)
    s_along = np.where(used, fit.reading_along, 0.0)
    g2 = (g**2).sum(axis=1)
    gu = np.einsum("ki,ki->k", g, station.directions)
    # reading error of sensor k: -g.(d o) from its origin, -s g.(d u) from its direction (d u = w x u)
    var = so**2 * g2 + su**2 * s_along**2 * (g2 - gu**2)
    C_sg = (D * var) @ D.T
    # sphere centre j off by d a_j: c_j = R (a_j + d a_j) + t; radius r_j + d r: d s_k = -|g_k| d r
    C_tg = sa**2 * np.einsum("nij,nkj->ik", A, A)
    if sr > 0:
        onehot = station.sphere_index[None, :] == np.arange(target.centres.shape[0])[:, None]  # (q, k)
        v = np.einsum("ik,qk->qi", D, onehot * -np.sqrt(g2))  # (q, 3)
        C_tg = C_tg + sr**2 * v.T @ v
    return C_sg, C_tg
