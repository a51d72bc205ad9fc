"""``aimmcal calibrate-chain`` as one call: two arms joined flange to flange, calibrated from their
joint readings alone (docs/chains.md).

:func:`calibrate_chain` checks the paths, reads the arms, the rows (a chain CSV or UR's
``chainMeasurement.dat``) and the connector, holds rows out (a row-number file, UR's verification
rows, or a seeded random fraction), identifies the loop
(:func:`aimmcal.identification.chain.identify_chain`), builds the results document and writes
``--out`` (both calibrated arms as YAML and URDF, the connector: all, or none) and ``--json``.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aimmcal.errors import DataError
from aimmcal.result import Result

__all__ = [
    "CHAIN_FILES",
    "UR_FIXTURE",
    "ChainRequest",
    "ChainSession",
    "calibrate_chain",
    "is_ur_chain_file",
    "read_validation_rows",
]

#: ``--connector`` value naming UR's nominal dual-robot calibration fixture (the default for UR files).
UR_FIXTURE = "ur-dual-fixture"

#: The files ``--out`` receives.
CHAIN_FILES = (
    "arm1_calibrated.yaml",
    "arm1_calibrated.urdf",
    "arm2_calibrated.yaml",
    "arm2_calibrated.urdf",
    "connector_calibrated.yaml",
)


@dataclass(frozen=True)
class ChainRequest:
    """What ``aimmcal calibrate-chain`` is asked to do: the two ``robots`` (files or presets), the ``data``
    rows, the ``connector`` (a YAML file, :data:`UR_FIXTURE`, or None: UR's fixture for a UR file), the
    hold-out (``validation_fraction`` with ``seed``, or the 1-based ``validation_rows`` file)."""

    robots: tuple[str, str]
    data: str
    connector: str | None = None
    validation_fraction: float | None = None
    validation_rows: str | None = None
    seed: int = 0
    compliance: bool = False
    robust: bool = False
    out_dir: str | None = None
    json_path: str | None = None


@dataclass(frozen=True, eq=False)
class ChainSession(Result):
    """What :func:`calibrate_chain` did: the nominal ``chain``, the fit ``fit``
    (:class:`~aimmcal.identification.chain.ChainCalibrationResult`), the ``calibration`` and ``validation`` rows, the
    loop errors ``before``/``after`` (held out) and ``fitted`` (rows used), the ``predicted`` held-out mean
    (mm), the ``split`` text, UR's own result from the file (``ur``, or None), the ``scale`` parameter held
    for the common scale, the results ``document``, the ``files`` written and the ``arms``' names."""

    chain: object
    fit: object
    calibration: object
    validation: object
    before: object
    after: object
    fitted: object
    predicted: float
    split: str
    ur: object
    scale: str | None
    document: dict
    files: tuple[Path, ...]
    arms: tuple[str, str]

    @property
    def success(self) -> bool:
        return True  # a session that fails raises

    @property
    def status(self) -> str:
        return str(self.fit.status)

    @property
    def message(self) -> str:
        return f"held-out loop error {self.after.position_mean_mm:.4f} mm mean"


def is_ur_chain_file(path: str | Path) -> bool:
    """A UR ``chainMeasurement.dat`` (its first non-empty line is a ``p[...] f[...]`` row)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096)  # bounded: a pipe or /dev/zero is refused later by the reader
    except OSError:
        return False
    return head.lstrip().startswith(b"p[")


def read_validation_rows(path: str | Path, n: int) -> np.ndarray:
    """Mask ``(n,)`` from a file of 1-based row numbers (commas, spaces or lines; ``#`` comments)."""
    from aimmcal.io.text import MAX_CSV_BYTES, read_text

    src = str(path)
    text = read_text(path, max_bytes=MAX_CSV_BYTES, what="row-number file")
    mask = np.zeros(n, dtype=bool)
    for k, line in enumerate(text.splitlines(), start=1):
        for tok in line.split("#", 1)[0].replace(",", " ").split():
            if not tok.isdigit() or not 1 <= int(tok) <= n:
                raise DataError(f"expected a row number in 1..{n}, got {tok!r}", source=f"{src}:{k}")
            mask[int(tok) - 1] = True
    if not mask.any():
        raise DataError("no row numbers", source=src)
    return mask


def _stats(e) -> dict:
    return {
        "n_rows": e.n_rows,
        "position_mean_mm": e.position_mean_mm,
        "position_std_mm": e.position_std_mm,
        "position_max_mm": e.position_max_mm,
        "orientation_mean_mrad": e.orientation_mean_mrad,
        "orientation_std_mrad": e.orientation_std_mrad,
        "orientation_max_mrad": e.orientation_max_mrad,
    }


def _ur_stats(s) -> dict | None:
    return None if s is None else dict(s.__dict__)


def _check(request: ChainRequest) -> None:
    """The ``--out``/``--json`` checks and the hold-out options (the path rule is the caller's)."""
    from aimmcal.io.outdir import check_outputs

    check_outputs(request.out_dir, request.json_path)
    f = request.validation_fraction
    if f is not None and request.validation_rows is not None:
        raise DataError("give --validation-fraction or --validation-rows, not both", source="--validation-rows")
    if f is not None and not (np.isfinite(f) and 0 < f < 1):
        raise DataError(f"must be in (0, 1), got {f}", source="--validation-fraction")


def _read_rows(request: ChainRequest, arm1, arm2):
    """The rows, UR's own result (a UR file) or None, and whether it is a UR file."""
    from aimmcal.io.chain_files import read_chain_csv, read_ur_chain_measurement

    joints = (arm1.n_joints, arm2.n_joints)
    if is_ur_chain_file(request.data):
        data, ur = read_ur_chain_measurement(request.data, joints=joints)
        return data, ur, True
    pr = tuple(tuple(t == "prismatic" for t in a.joint_types) for a in (arm1, arm2))
    return read_chain_csv(request.data, joints=joints, prismatic=pr), None, False  # type: ignore[arg-type]


def _connected(request: ChainRequest, arm1, arm2, ur_file: bool):
    """The nominal closed chain: the arms joined by the connector."""
    from aimmcal.io.chain_files import load_connector, ur_dual_fixture
    from aimmcal.kinematics.loop import ClosedChain

    if request.connector is None and not ur_file:
        raise DataError("a chain CSV needs --connector (a connector YAML, see docs/chains.md)", source="--connector")
    X, Y = ur_dual_fixture() if (request.connector or UR_FIXTURE) == UR_FIXTURE else load_connector(request.connector)
    return ClosedChain.from_arms(arm1, arm2, T_flange1_flange2=X, T_base1_base2=Y)


def _held_out(request: ChainRequest, n: int, ur_file: bool) -> tuple[np.ndarray, str]:
    """The mask ``(n,)`` of held-out rows and how it was chosen."""
    from aimmcal.io.chain_files import ur_verification_rows

    if request.validation_rows is not None:
        return read_validation_rows(request.validation_rows, n), f"rows of {request.validation_rows}"
    if request.validation_fraction is None and ur_file:
        return ur_verification_rows(n), "UR's verification rows (every 6th)"
    f = 0.25 if request.validation_fraction is None else request.validation_fraction
    k = int(round(f * n))
    if not 1 <= k < n:
        raise DataError(f"{f} of {n} rows holds out {k}", source="--validation-fraction")
    held = np.zeros(n, dtype=bool)
    held[np.random.default_rng(request.seed).choice(n, k, replace=False)] = True
    return held, f"random {f:g} (seed {request.seed})"


def _parameters(chain, res) -> list[dict]:
    rows = []
    for i, n in enumerate(chain.parameter_names):
        free = n in res.free
        rows.append(
            {
                "name": n,
                "unit": "rad/(N*m)" if chain.is_compliance(n) else ("rad" if chain.is_angular(n) else "mm"),
                "nominal": float(chain.parameters[i]),
                "estimate": float(res.chain.parameters[i]),
                "std": res.std_of(n) if free else None,
                "fixed": None if free else res.identifiability.reason(n),
            }
        )
    return rows


def chain_document(request: ChainRequest, chain, res, cal, val, errors: dict, predicted: float, split: str, ur, scale) -> dict:
    """The results document of ``calibrate-chain`` (docs/chains.md); ``errors``: the loop errors ``before``,
    ``after`` and ``calibration``."""
    return {
        "command": "calibrate-chain",
        "robots": list(request.robots),
        "data": str(request.data),
        "units": {"length": "mm", "angle": "rad", "orientation_error": "mrad", "compliance": "rad/(N*m)"},
        "split": split,
        "calibration_rows": [int(r) for r in cal.rows],
        "validation_rows": [int(r) for r in val.rows],
        **{k: _stats(v) for k, v in errors.items()},
        "predicted_after_mean_mm": predicted,
        "rank": res.rank,
        "n_parameters": chain.n_parameters,
        "scale_reference": scale,
        "sigma_position_mm": res.sigma_position_mm,
        "sigma_orientation_mrad": 1e3 * res.sigma_orientation_rad,
        "downweighted_rows": [int(cal.rows[i]) for i in res.downweighted_rows],
        "status": res.status,
        "iterations": res.iterations,
        "parameters": _parameters(chain, res),
        "T_flange1_flange2": res.chain.T_flange1_flange2().tolist(),
        "T_base1_base2": res.chain.T_base1_base2().tolist(),
        "ur_result": None
        if ur is None
        else {"calibration": _ur_stats(ur.calibration), "verification": _ur_stats(ur.verification), "n_selected": ur.n_selected},
    }


def write_chain_files(res, infos, request: ChainRequest) -> tuple[Path, ...]:
    """Both calibrated arms (YAML with their robot files' extras, URDF) and the connector into ``--out``."""
    from aimmcal.io.chain_files import save_connector
    from aimmcal.io.outdir import files_into
    from aimmcal.io.robot_info import save_robot_with_info
    from aimmcal.io.urdf import save_urdf

    d = Path(request.out_dir)
    a1, a2 = res.chain.calibrated_arms()
    note = f"calibrated by aimmcal calibrate-chain from {request.data}"
    with files_into(d) as stage:
        for k, (arm, info) in enumerate(((a1, infos[0]), (a2, infos[1])), start=1):
            named = arm.with_parameters(arm.parameters, name=f"{arm.name}-arm{k}-calibrated")
            save_robot_with_info(
                named, info, stage / f"arm{k}_calibrated.yaml", description=f"{note} (arm {k}; base in arm 1's base frame)"
            )
            save_urdf(named, stage / f"arm{k}_calibrated.urdf", motion=info.motion)
        save_connector(stage / CHAIN_FILES[4], res.chain.T_flange1_flange2(), res.chain.T_base1_base2(), description=note)
    return tuple(d / name for name in CHAIN_FILES)


def calibrate_chain(
    request: ChainRequest, *, busy: Callable[[str], contextlib.AbstractContextManager] | None = None
) -> ChainSession:
    """Run ``aimmcal calibrate-chain`` (module docs); ``busy(text)``: a context manager shown while the loop is identified."""
    from aimmcal.identification.chain import identify_chain, loop_errors
    from aimmcal.io.atomic import atomic_write_text
    from aimmcal.io.robot_info import load_robot_info

    _check(request)
    infos = [load_robot_info(r) for r in request.robots]
    arm1, arm2 = (i.model for i in infos)
    data, ur, ur_file = _read_rows(request, arm1, arm2)
    chain = _connected(request, arm1, arm2, ur_file)
    if request.compliance and not data.has_torques:
        raise DataError(
            "--compliance needs joint torques (tau columns / f[...] values); the rows have none", source=str(request.data)
        )
    held, split = _held_out(request, len(data), ur_file)
    cal, val = data.subset(~held), data.subset(held)
    candidates = [n for n in chain.parameter_names if request.compliance or not chain.is_compliance(n)]
    with (busy or (lambda text: contextlib.nullcontext()))(
        f"identifying the loop of {arm1.name} + {arm2.name} from {len(cal)} rows …"
    ):
        res = identify_chain(chain, cal, candidates=candidates, loss="soft_l1" if request.robust else "linear")
    errors = {
        "before": loop_errors(chain, val),
        "after": loop_errors(res.chain, val),
        "calibration": loop_errors(res.chain, cal.subset(res.rows_used)),
    }
    predicted = float(res.predicted_loop_error_mm(val).mean())
    scale = next((f.name for f in res.identifiability.fixed if f.reason.startswith("common scale")), None)
    doc = chain_document(request, chain, res, cal, val, errors, predicted, split, ur, scale)
    files = write_chain_files(res, infos, request) if request.out_dir else ()
    if request.json_path:
        atomic_write_text(request.json_path, json.dumps(doc, indent=2, allow_nan=True) + "\n")
    return ChainSession(
        chain=chain,
        fit=res,
        calibration=cal,
        validation=val,
        before=errors["before"],
        after=errors["after"],
        fitted=errors["calibration"],
        predicted=predicted,
        split=split,
        ur=ur,
        scale=scale,
        document=doc,
        files=files,
        arms=(arm1.name, arm2.name),
    )
