"""``graspbench simulate``: command each method's answer to the hand in MuJoCo and see whether it holds.

    graspbench simulate --set NAME|DIR [--assets WHEEL|DIR] [--methods A,B] [--faces 4,16]
        [--pyramids outer,inner] [--safety 1,0.9,0.8] [--contact-models scene,elliptic]
        [--grasps N] [--torque-limits] [--no-torsion] [--json] [--out FILE]

The engine and what it measures: :mod:`runners.simulate`. ``--json`` prints a JSON list, one object
per (method setting, safety, contact model) with the keys ``runners.simulate.SUMMARY_KEYS``;
``--out`` writes those rows and every grasp's record (the report's input).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import tempfile
import zipfile
from pathlib import Path
from typing import Any

from graspbench.methods import UnknownMethodError, get_method

from ..errors import UsageError

DEFAULT_METHODS = ("qp-clarabel", "socp-clarabel", "qp-margin", "socp-margin")
DEFAULT_FACES = (4, 16)
DEFAULT_PYRAMIDS = ("outer", "inner")
DEFAULT_SAFETY = (1.0, 0.9, 0.8)


def add_parser(sub: Any) -> None:
    p = sub.add_parser("simulate", help="command each method's forces to the hand in MuJoCo: does the grasp hold?")
    p.add_argument("--set", required=True, metavar="NAME|DIR", help="a physics set (its problems carry their state)")
    p.add_argument(
        "--assets",
        help="the scene files: the gymnasium-robotics wheel (.whl) or a folder (default: the installed package)",
    )
    p.add_argument("--methods", default=",".join(DEFAULT_METHODS), help="comma-separated method names")
    p.add_argument("--faces", default=",".join(map(str, DEFAULT_FACES)), help="pyramid face counts (pyramid methods)")
    p.add_argument("--pyramids", default=",".join(DEFAULT_PYRAMIDS), help="outer, inner (pyramid methods)")
    p.add_argument("--safety", default=",".join(f"{s:g}" for s in DEFAULT_SAFETY), help="friction safety factors s")
    p.add_argument("--contact-models", default="scene,elliptic", help="scene (the file's own) and/or elliptic")
    p.add_argument("--grasps", type=int, help="only the first N settled grasps (a quick run)")
    p.add_argument(
        "--torque-limits",
        action="store_true",
        help="solve with the set's joint-torque rows (default: without; the simulation applies torques unlimited)",
    )
    p.add_argument("--no-torsion", action="store_true", help="solve as point contacts (drop each contact's torsion)")
    p.add_argument("--json", action="store_true", help="print the rows as a JSON list")
    p.add_argument("--out", help="write the rows and every grasp's record to this JSON file")
    p.set_defaults(handler=run)


def _floats(text: str, flag: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UsageError(f"{flag}: a comma-separated list of numbers, got {text!r}") from None
    if not values or not all(math.isfinite(v) and 0.0 < v <= 1.0 for v in values):
        raise UsageError(f"{flag}: each factor must be in (0, 1], got {text!r}")
    return values


def _names(text: str, flag: str, allowed: tuple[str, ...] | None = None) -> list[str]:
    names = [v.strip() for v in text.split(",") if v.strip()]
    if not names:
        raise UsageError(f"{flag}: empty list")
    bad = [n for n in names if allowed is not None and n not in allowed]
    if bad:
        raise UsageError(f"{flag}: {bad[0]!r} is not one of {', '.join(allowed or ())}")
    return names


def settings(methods: list[str], faces: list[int], pyramids: list[str]) -> list[Any]:
    """The method settings: a pyramid method at every face count and pyramid, an exact-cone one once."""
    from ..simulate import Setting

    out = []
    for name in methods:
        cls = get_method(name)  # UnknownMethodError: one line, exit 2
        if not cls.available():
            raise UnknownMethodError(f"method {name!r} needs {', '.join(cls.requires)}, not installed")
        if str(cls.cone) == "exact":
            out.append(Setting(name, {}))
        else:
            out.extend(Setting(name, {"faces": m, "pyramid": p}) for p in pyramids for m in faces)
    return out


def _default_assets() -> Path | None:
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or not spec.origin:
        return None
    return Path(spec.origin).parent / "envs" / "assets"


def _assets(args: argparse.Namespace, manifest: dict[str, Any], scratch: Path) -> Path:
    from graspbench.problems.physics import ASSET_PREFIX, file_sha256

    given = Path(args.assets) if args.assets else _default_assets()
    if given is None:
        raise UsageError("simulate needs --assets (the gymnasium-robotics wheel or a folder of the set's scenes)")
    if given.is_file():
        recorded = manifest.get("assets", {}).get("sha256")
        if recorded and file_sha256(given) != recorded:
            raise UsageError(
                f"--assets {given}: sha256 differs from the set manifest's assets.sha256 ({recorded[:16]}...)"
            )
        if given.suffix != ".whl":
            raise UsageError(f"--assets {given}: not a wheel (.whl) or a folder")
        try:
            with zipfile.ZipFile(given) as wheel:
                members = [n for n in wheel.namelist() if n.startswith(ASSET_PREFIX)]
                if not members:
                    raise UsageError(f"--assets {given}: holds no {ASSET_PREFIX}")
                wheel.extractall(scratch, members)
        except zipfile.BadZipFile as err:
            raise UsageError(f"--assets {given}: {err}") from None
        return scratch / ASSET_PREFIX
    if not given.is_dir():
        raise UsageError(f"--assets {given}: no such file or folder")
    return given / ASSET_PREFIX if (given / ASSET_PREFIX).is_dir() else given


def run(args: argparse.Namespace) -> int:
    from graspbench.problems.sets import find_set

    from .. import simulate as engine

    try:
        problem_set = find_set(args.set)
    except (ValueError, OSError) as err:
        raise UsageError(f"--set {args.set}: {err}") from None
    safeties = _floats(args.safety, "--safety")
    contact_models = _names(args.contact_models, "--contact-models", engine.CONTACT_MODELS)
    pyramids = _names(args.pyramids, "--pyramids", ("outer", "inner"))
    try:
        faces = [int(v) for v in _names(args.faces, "--faces")]
    except ValueError:
        raise UsageError(f"--faces: a comma-separated list of integers, got {args.faces!r}") from None
    chosen = settings(_names(args.methods, "--methods"), faces, pyramids)
    try:
        import mujoco  # noqa: F401
    except ImportError as err:
        raise UsageError(f"simulate needs mujoco (pip install 'graspbench[physics]'): {err}") from None
    problems = [(f, p) for case in problem_set.cases for f, p in zip(case.files, case.problems, strict=True)]
    grasps = engine.settled_problems(problems)
    if not grasps or not any("state" in p.metadata for _, p in grasps):
        raise UsageError(f"--set {args.set}: no settled grasp state with a recorded simulator state (metadata.state)")
    if args.grasps is not None:
        if args.grasps < 1:
            raise UsageError(f"--grasps must be >= 1, got {args.grasps}")
        grasps = grasps[: args.grasps]
    with tempfile.TemporaryDirectory() as scratch:
        folder = _assets(args, problem_set.manifest, Path(scratch))
        try:
            records = engine.simulate_grasps(
                grasps,
                engine.Scenes.of(folder),
                chosen,
                safeties,
                contact_models,
                torsion=not args.no_torsion,
                torque_limits=args.torque_limits,
            )
        except (engine.SimulateError, engine.StateError) as err:
            raise UsageError(str(err)) from None
    rows = engine.summarize(records)
    if args.out:
        run_settings = {**_run_settings(), "torsion": not args.no_torsion, "torque_limits": args.torque_limits}
        document = {"set": problem_set.name, "settings": run_settings, "rows": rows, "grasps": records}
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        text = json.dumps(_safe(document), separators=(",", ":"), allow_nan=False)
        Path(args.out).write_text(text.replace('},{"problem"', '},\n{"problem"') + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(_safe(rows), indent=1, allow_nan=False))
    else:
        print(table(rows))
    return 0


def _run_settings() -> dict[str, Any]:
    import mujoco

    from .. import simulate as engine

    return {
        "hold_s": engine.HOLD_S,
        "drift_m": engine.DRIFT_M,
        "drift_rad": engine.DRIFT_RAD,
        "mujoco": mujoco.__version__,
    }


def _safe(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_safe(v) for v in value]
    return value


def _fmt(value: Any, spec: str) -> str:
    return format("-", f">{spec.split('.')[0]}") if value is None else format(value, spec)


def table(rows: list[dict[str, Any]]) -> str:
    head = f"{'method':34} {'s':>4} {'contacts':9} {'grasps':>6} {'cmd':>4} {'held':>4} {'rate':>5} "
    head += f"{'drift mm':>8} {'f err':>6}  confusion F:held/drop I:held/drop"
    lines = [head]
    for r in rows:
        label = r["method"] + (f" {r['options']['pyramid']} m={r['options']['faces']}" if r["options"] else "")
        drift = None if r["median_drift_m"] is None else r["median_drift_m"] * 1e3
        lines.append(
            f"{label:34} {r['safety']:4.2f} {r['contact_model']:9} {r['grasps']:6d} {r['predicted_feasible']:4d} "
            f"{r['held']:4d} {_fmt(r['hold_rate'], '5.2f')} {_fmt(drift, '8.2f')} "
            f"{_fmt(r['median_force_error'], '6.2f')}  F {r['feasible_held']}/{r['feasible_dropped']} "
            f"I {r['infeasible_held']}/{r['infeasible_dropped']}"
        )
    return "\n".join(lines)


__all__ = ["add_parser", "run", "settings", "table"]
