"""Sweeps: TOML configuration, command-line overrides, method selection and task expansion.

A configuration file (``runners/configs/*.toml``) holds top-level keys (see ``DEFAULTS``) plus the
tables ``[options.<method>]`` (method options) and ``[family_params.<family>]`` (family parameters).
The expansion is deterministic: the same configuration gives the same problems, ids and tasks.
"""

from __future__ import annotations

import difflib
import fnmatch
import hashlib
import importlib
import importlib.util
import itertools
import json
import math
import os
import subprocess
import sys
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from graspbench.methods import ACCURACY, Method, MethodContractError, all_methods, register
from graspbench.methods.registry import builtin_methods, stdout_to_stderr
from graspbench.problems import GraspProblem, ProblemError, problem_to_dict
from graspbench.problems.families import FAMILIES, UNKNOWN, generate_cases, get_family, problem_id, takes_mu_range
from graspbench.problems.sets import find_set, pick_cases

from .tasks import CellTask, RefsTask
from .timing import NULL_METHOD, register_null_method

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
DEFAULT_CONFIG = "quick.toml"

DEFAULTS: dict[str, Any] = {
    "name": "",
    "methods": ["*"],  # names, globs or method families; "*" never selects the null method
    "families": ["paper", "sphere"],
    "faces": [4, 8, 16],
    "pyramids": ["outer"],
    "n": [3, 4],
    "mu": [0.5],
    "problems_per_cell": 2,
    "seed": 0,
    "accuracy": "mid",  # given to every method with an "accuracy" option; also the check's tolerance
    "repeats": 20,
    "time_limit": 10.0,  # seconds per solve
    "max_timing_s": 1.0,  # stop timed repeats once this much solving time has accumulated
    "kill_grace_s": 10.0,  # a worker past every solve's limit plus this is killed (hangs in C code)
    "warm_start": True,  # trajectories: warm-start each step from the previous one
    "jobs": 1,
    "memory_limit_mb": 4096,  # per worker (RLIMIT_AS); 0 for none
    "blas_threads": 1,
    "plugins": [],  # modules (or .py files) whose Method classes are registered, in parent and workers
    "options": {},  # method -> {option: value}
    "family_params": {},  # family -> {parameter: value}
    "sets": [],  # problem sets (committed names or folders), each run as its own family
    "set_cases": 0,  # cases taken from each set, spread evenly over it; 0 takes every case
    # [lo, hi]: each generated case draws its mu uniformly in it (the mu grid then applies only to
    # families that ignore the range); [] takes the mu grid
    "mu_range": [],
    "problems_per_n": {},  # n (a string key) -> problems per cell at that n, over problems_per_cell
    "family_counts": {},  # family -> problems per cell of that family at every n, over the two above
    # method name or glob -> {repeats, time_limit, max_timing_s, max_cases, max_n}: a slow method's
    # budget (max_cases: at most this many cases of each (family or set, n); max_n: no case of more
    # contacts); the report states each
    "method_budgets": {},
}
BUDGET_KEYS = ("repeats", "time_limit", "max_timing_s", "max_cases", "max_n")


class ConfigError(ValueError):
    """A bad configuration file or override; one line."""


def find_config(name: str) -> Path:
    """A path as given, else a file of ``runners/configs/`` (``quick`` or ``quick.toml``)."""
    path = Path(name)
    if path.is_file():
        return path
    for candidate in (CONFIG_DIR / name, CONFIG_DIR / f"{name}.toml"):
        if candidate.is_file():
            return candidate
    raise ConfigError(f"no configuration file {name!r} (built in: {', '.join(sorted(builtin_configs()))})")


def builtin_configs() -> list[str]:
    return [p.name for p in CONFIG_DIR.glob("*.toml")]


def load_config(name: str | None = None) -> dict[str, Any]:
    path = find_config(name or DEFAULT_CONFIG)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read: {err}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: {err}") from None
    try:
        return validate_config(data)
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None


# Bounds on the integer settings: each value beyond them is a mistake (or an OOM), not a sweep.
INTEGER_BOUNDS = {
    "problems_per_cell": (1, 10_000),
    "repeats": (1, 1_000_000),
    "jobs": (1, 4096),
    "blas_threads": (1, 4096),
    "seed": (0, 2**63 - 1),
    "memory_limit_mb": (0, 2**40),
    "set_cases": (0, 1_000_000),
}
MAX_CONTACTS = 1000  # as in a problem file
MAX_SECONDS = 1e6


def _list_of(value: Any, kind: type | tuple[type, ...], key: str) -> list:
    """A non-empty list of ``kind``, duplicates dropped (first occurrence kept): a grid value given
    twice is one grid point, not two computations of one stored cell."""
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{key} must be a non-empty list")
    out: list = []
    for item in value:
        if isinstance(item, bool) or not isinstance(item, kind):
            raise ConfigError(f"{key}: {item!r} has the wrong type")
        if isinstance(item, float) and not math.isfinite(item):
            raise ConfigError(f"{key}: {item!r} is not a finite number")
        if item not in out:
            out.append(item)
    return out


def validate_config(data: Mapping[str, Any]) -> dict[str, Any]:
    """Defaults filled in, types and values checked; unknown keys rejected."""
    unknown = sorted(set(data) - set(DEFAULTS))
    if unknown:
        raise ConfigError(f"unknown key {unknown[0]!r} (known: {', '.join(DEFAULTS)})")
    config = json.loads(json.dumps(DEFAULTS))
    config.update(json.loads(json.dumps(dict(data))))
    config["methods"] = _list_of(config["methods"], str, "methods")
    config["sets"] = _sets_checked(config["sets"])
    if not (config["families"] == [] and config["sets"]):  # a sweep of sets alone has no families
        config["families"] = _list_of(config["families"], str, "families")
    for family in config["families"]:
        get_family_checked(family)
    config["faces"] = _list_of(config["faces"], int, "faces")
    for m in config["faces"]:
        if not 3 <= m <= 4096:
            raise ConfigError(f"faces: {m} is outside [3, 4096]")
    config["pyramids"] = _list_of(config["pyramids"], str, "pyramids")
    for kind in config["pyramids"]:
        if kind not in ("outer", "inner"):
            raise ConfigError(f"pyramids: unknown pyramid {kind!r}; choose outer or inner")
    config["n"] = _list_of(config["n"], int, "n")
    if any(not 1 <= n <= MAX_CONTACTS for n in config["n"]):
        raise ConfigError(f"n: contact counts must be in [1, {MAX_CONTACTS}]")
    config["mu"] = _list_of([float(v) for v in _list_of(config["mu"], (int, float), "mu")], float, "mu")
    if any(not 0 < v <= 1e12 for v in config["mu"]):
        raise ConfigError("mu: friction coefficients must be in (0, 1e12]")
    for key, (low, high) in INTEGER_BOUNDS.items():
        value = config[key]
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            raise ConfigError(f"{key} must be an integer in [{low}, {high}], got {_short(value)}")
    for key in ("time_limit", "max_timing_s", "kill_grace_s"):
        value = config[key]
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not 0 < value <= MAX_SECONDS  # inf and nan fail here too
        ):
            raise ConfigError(f"{key} must be a finite number of seconds in (0, {MAX_SECONDS:g}], got {_short(value)}")
        config[key] = float(value)
    if config["accuracy"] not in ACCURACY:
        raise ConfigError(f"accuracy must be one of {', '.join(ACCURACY)}, got {config['accuracy']!r}")
    if not isinstance(config["warm_start"], bool):
        raise ConfigError("warm_start must be true or false")
    if not isinstance(config["plugins"], list) or not all(isinstance(p, str) for p in config["plugins"]):
        raise ConfigError("plugins must be a list of module names or .py paths")
    for key in ("options", "family_params"):
        table = config[key]
        if not isinstance(table, dict) or not all(isinstance(v, dict) for v in table.values()):
            raise ConfigError(f"[{key}.<name>] tables must map option names to values")
    for family, params in config["family_params"].items():
        get_family_checked(family).resolve_params(params)
    _check_grid_extras(config)
    if not isinstance(config["name"], str):
        raise ConfigError("name must be a string")
    return config


def _positive_int(value: Any, where: str, high: int = 10_000) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= high:
        raise ConfigError(f"{where} must be an integer in [1, {high}], got {_short(value)}")
    return value


def _check_grid_extras(config: dict[str, Any]) -> None:
    """``mu_range``, ``problems_per_n`` and ``method_budgets``, checked in place."""
    mu_range = config["mu_range"]
    if not isinstance(mu_range, list) or len(mu_range) not in (0, 2) or any(
        isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) for v in mu_range
    ):
        raise ConfigError(f"mu_range must be [] or [lo, hi] (numbers), got {_short(mu_range)}")
    if mu_range and not 0 < mu_range[0] <= mu_range[1] <= 1e12:
        raise ConfigError(f"mu_range must have 0 < lo <= hi, got {_short(mu_range)}")
    config["mu_range"] = [float(v) for v in mu_range]
    per_n = config["problems_per_n"]
    if not isinstance(per_n, dict):
        raise ConfigError("problems_per_n must be a table of n = count")
    checked = {}
    for key, value in per_n.items():
        try:
            n = int(key)
        except ValueError:
            raise ConfigError(f"problems_per_n: {key!r} is not a contact count") from None
        checked[str(n)] = _positive_int(value, f"problems_per_n.{key}")
    config["problems_per_n"] = checked
    counts = config["family_counts"]
    if not isinstance(counts, dict):
        raise ConfigError("family_counts must be a table of family = count")
    for family, value in counts.items():
        get_family_checked(family)
        _positive_int(value, f"family_counts.{family}")
    budgets = config["method_budgets"]
    if not isinstance(budgets, dict) or not all(isinstance(v, dict) for v in budgets.values()):
        raise ConfigError("[method_budgets.<method>] tables must map budget keys to values")
    for method, budget in budgets.items():
        for key, value in budget.items():
            where = f"method_budgets.{method}.{key}"
            if key not in BUDGET_KEYS:
                raise ConfigError(f"{where}: unknown budget key (known: {', '.join(BUDGET_KEYS)})")
            if key in ("repeats", "max_cases", "max_n"):
                _positive_int(value, where, 1_000_000)
            elif isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value <= MAX_SECONDS:
                raise ConfigError(f"{where} must be a number of seconds in (0, {MAX_SECONDS:g}], got {_short(value)}")


def method_budget(name: str, config: Mapping[str, Any]) -> dict[str, Any]:
    """A method's budget: the first ``method_budgets`` entry whose name or glob matches it."""
    for pattern, budget in config.get("method_budgets", {}).items():
        if name == pattern or fnmatch.fnmatchcase(name, pattern):
            return dict(budget)
    return {}


def ignores_faces(name: str) -> bool:
    """A method on which the face count m has no effect: an exact-cone method, or one that declares
    it (``ignores_faces = True`` on its class). Its cells are one per case, stored at faces 0 and
    pyramid ``exact``, as the references of the exact cone are."""
    cls = all_methods()[name]
    return bool(getattr(cls, "ignores_faces", str(getattr(cls, "cone", "")) == "exact"))


def _sets_checked(value: Any) -> list[str]:
    """Set names or folders, each loaded and validated (a bad manifest is a one-line error)."""
    if not isinstance(value, list) or not all(isinstance(item, str) and item for item in value):
        raise ConfigError("sets must be a list of problem-set names or folders")
    names = []
    for item in value:
        try:
            name = find_set(item).name
        except ProblemError as err:
            raise ConfigError(f"set {err!s}") from None
        if name in names:
            raise ConfigError(f"sets: two sets are named {name!r}")
        names.append(name)
    return list(value)


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def get_family_checked(name: str) -> Any:
    try:
        return get_family(name)
    except ValueError as err:
        raise ConfigError(str(err)) from None


def _split(text: str) -> list[str]:
    return [item.strip() for item in text.split(",") if item.strip()]


def apply_overrides(config: dict[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Command-line values (strings for the list flags) over the file's; None means not given."""
    out = dict(config)
    converters = {
        "methods": _split,
        "families": _split,
        "pyramids": _split,
        "sets": _split,
        "faces": lambda s: [_int(v, "--faces") for v in _split(s)],
        "n": lambda s: [_int(v, "--n") for v in _split(s)],
        "mu": lambda s: [_float(v, "--mu") for v in _split(s)],
    }
    for key, value in overrides.items():
        if value is None:
            continue
        out[key] = converters[key](value) if key in converters and isinstance(value, str) else value
    return validate_config(out)


def _int(text: str, flag: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise ConfigError(f"{flag} expects integers, got {text!r}") from None


def _float(text: str, flag: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ConfigError(f"{flag} expects numbers, got {text!r}") from None


# --- plugins and methods ---------------------------------------------------------------------------


# A plugin's import, tried first in a child process by the parent of a sweep, must end within this.
PLUGIN_PROBE_TIMEOUT_S = 60.0
_PROBE_MARK = "graspbench-plugin-probe-done"
_probed: set[str] = set()


def load_plugins(plugins: list[str], probe: bool = False) -> None:
    """Import each plugin (module name or .py path) and register its Method subclasses. Called in
    the parent and in every worker, so both know the same methods. With ``probe`` (the parent of a
    sweep) each plugin is first imported in a child process: one whose import ends the process
    (``os._exit``, a signal) or hangs is refused in one line instead of taking the command down."""
    register_null_method()
    for spec in plugins:
        if probe:
            _probe_plugin(spec)
        with stdout_to_stderr():  # what a plugin prints at import never lands in a command's output
            module = _import_plugin(spec)
        for value in vars(module).values():
            if (
                isinstance(value, type)
                and issubclass(value, Method)
                and value.__module__ == module.__name__
                and getattr(value, "name", "")
                and not value.__name__.startswith("_")
            ):
                if not isinstance(value.name, str) or not value.name.isprintable() or len(value.name) > 100:
                    raise ConfigError(f"plugin {spec!r}: method name {value.name!r} is not a printable name")
                existing = all_methods().get(value.name)
                if existing is None:
                    try:
                        register(value)
                    except MethodContractError as err:
                        raise ConfigError(f"plugin {spec!r}: {err}") from None
                elif existing is not value and existing.__qualname__ != value.__qualname__:
                    raise ConfigError(f"plugin {spec!r}: a method named {value.name!r} is already registered")


def _probe_plugin(spec: str) -> None:
    """Import ``spec`` in a child process (once per spec and process). An import that raises is
    left to the parent's own import, which reports it; one that never comes back is refused here."""
    if spec in _probed:
        return
    code = (
        "import sys\n"
        "from graspbench.runners.sweep import _import_plugin\n"
        "try:\n    _import_plugin(sys.argv[1])\n"
        "finally:\n    print(sys.argv[2], flush=True)\n"
    )
    command = [sys.executable, "-c", code, spec, _PROBE_MARK]
    try:
        child = subprocess.run(command, capture_output=True, text=True, timeout=PLUGIN_PROBE_TIMEOUT_S, check=False)
    except subprocess.TimeoutExpired:
        raise ConfigError(
            f"plugin {spec!r} cannot be imported: its import did not finish within {PLUGIN_PROBE_TIMEOUT_S:g} s"
        ) from None
    if _PROBE_MARK not in child.stdout.splitlines():
        status = child.returncode
        raise ConfigError(f"plugin {spec!r} cannot be imported: its import ended the process (exit status {status})")
    _probed.add(spec)


def _import_plugin(spec: str) -> Any:
    try:
        if spec.endswith(".py"):
            path = Path(spec).resolve()
            name = "graspbench_plugin_" + hashlib.sha256(str(path).encode()).hexdigest()[:12]
            if name in sys.modules:
                return sys.modules[name]
            loader_spec = importlib.util.spec_from_file_location(name, path)
            if loader_spec is None or loader_spec.loader is None:
                raise ImportError(f"cannot load {path}")
            module = importlib.util.module_from_spec(loader_spec)
            sys.modules[name] = module
            loader_spec.loader.exec_module(module)
            return module
        if importlib.util.find_spec(spec.split(".")[0]) is None and os.getcwd() not in sys.path:
            sys.path.append(os.getcwd())  # plugins named relative to the working folder (like pytest)
        return importlib.import_module(spec)
    except (Exception, SystemExit) as err:  # a plugin that exits at import must not end the command
        raise ConfigError(f"plugin {spec!r} cannot be imported: {type(err).__name__}: {err}") from None


def method_code(methods: list[str]) -> dict[str, str]:
    """Each method's code identity: a hash of the source file of the module that defines it (a
    plugin edited between a run and its resume has another)."""
    out = {}
    for name in methods:
        cls = all_methods()[name]
        path = getattr(sys.modules.get(cls.__module__), "__file__", None)
        try:
            source = Path(path).read_bytes() if path else cls.__qualname__.encode()
        except OSError:
            source = cls.__qualname__.encode()
        out[name] = hashlib.sha256(source).hexdigest()[:16]
    return out


def select_methods(patterns: list[str]) -> tuple[list[str], list[str]]:
    """Registered method names matching any pattern (a name, a glob or a method family), in registry
    order, and a note for each one skipped as unavailable. ``*``-style globs skip the null method and
    the margin objective's methods (named only: their feasible set is not the problem's, so the
    sweep's expected status, from the least-norm references, would count a right "infeasible" as wrong)."""
    registry = all_methods()
    chosen: list[str] = []
    notes: list[str] = []
    for pattern in patterns:
        matched = [
            name
            for name, cls in registry.items()
            if name == pattern
            or cls.family == pattern
            or (name != NULL_METHOD and str(cls.objective) != "margin_l2" and fnmatch.fnmatchcase(name, pattern))
        ]
        if not matched:
            offered = [name for name in registry if name != NULL_METHOD]  # the harness's own, not a choice
            close = difflib.get_close_matches(pattern, offered, n=1, cutoff=0.5)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(f"no method matches {pattern!r} (known: {', '.join(offered)}){hint}")
        chosen += [name for name in matched if name not in chosen]
    selected = []
    for name in chosen:
        cls = registry[name]
        if cls.available():
            selected.append(name)
        else:
            notes.append(f"skipped method {name!r}: needs {', '.join(cls.requires)} (not installed)")
    return selected, notes


def method_settings(name: str, config: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The method's resolved option settings. Config options are grids (benchopt style): a list
    value gives one setting per element, several lists their product. The sweep's accuracy is
    added where the method has an ``accuracy`` option and the config does not set it."""
    cls = all_methods()[name]
    given = dict(config["options"].get(name, {}))
    if "accuracy" in cls.options and "accuracy" not in given:
        given["accuracy"] = config["accuracy"]
    keys = list(given)
    grids = [value if isinstance(value, list) else [value] for value in given.values()]
    settings: list[dict[str, Any]] = []
    for combo in itertools.product(*grids):
        resolved = cls.resolve_options(dict(zip(keys, combo, strict=True)))
        if resolved not in settings:  # a value given twice is one setting
            settings.append(resolved)
    return settings


# --- expansion -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CaseSpec:
    """One case: a problem, or a trajectory's steps, with the grid point it came from."""

    family: str
    n: int
    mu: float
    name: str
    problems: tuple[GraspProblem, ...]
    ids: tuple[str, ...]
    trajectory: bool

    @property
    def expected(self) -> str:
        return str(self.problems[0].metadata.get("expected", UNKNOWN))


def expand_cases(config: Mapping[str, Any]) -> list[CaseSpec]:
    cases = []
    for family in config["families"]:
        spec = FAMILIES[family]
        params = config["family_params"].get(family, {})
        mu_range = tuple(config.get("mu_range") or ()) or None
        ranged = mu_range is not None and takes_mu_range(family)
        for n in spec.contact_counts(config["n"]):
            count = int(config.get("family_counts", {}).get(
                family, config.get("problems_per_n", {}).get(str(n), config["problems_per_cell"])))
            for mu in [mu_range[0]] if ranged else spec.frictions(config["mu"]):
                for case in generate_cases(family, n, mu, count, config["seed"], params, mu_range if ranged else None):
                    cases.append(
                        CaseSpec(
                            family,
                            n,
                            float(case[0].metadata["params"]["mu"]) if ranged else float(mu),
                            str(case[0].metadata.get("case", case[0].name)),
                            case,
                            tuple(problem_id(p) for p in case),
                            spec.trajectory,
                        )
                    )
    for name_or_path in config.get("sets", []):
        problem_set = find_set(name_or_path)
        for case in pick_cases(problem_set, int(config.get("set_cases", 0))):
            first = case.problems[0]
            cases.append(
                CaseSpec(
                    problem_set.name,
                    first.n_contacts,
                    float(min(first.grasp.mu)),
                    f"{problem_set.name}/{case.name}",
                    case.problems,
                    tuple(problem_id(p) for p in case.problems),
                    case.trajectory,
                )
            )
    return cases


def options_json(options: Mapping[str, Any]) -> str:
    return json.dumps(dict(options), sort_keys=True, separators=(",", ":"))


def task_key(case: CaseSpec, method: str, options: str, faces: int, pyramid: str, warm: bool) -> str:
    """The cell's identity: its case (family or set, and case name) as well as its problems, so two
    cases holding one problem (a set's copy of a family's grasp, two trajectories from one state)
    are two cells."""
    text = json.dumps([case.family, case.name, list(case.ids), method, options, faces, pyramid, warm])
    return hashlib.sha256(text.encode()).hexdigest()[:24]


# The face grid point of a method that ignores m: one cell per case (the exact cone's references are
# stored at faces 0 too).
NO_FACES = (0, "exact")


def cell_tasks(config: Mapping[str, Any], cases: list[CaseSpec], methods: list[str]) -> list[CellTask]:
    """One task per (case, method, faces, pyramid): what a worker runs (payload without references).
    A method that ``ignores_faces`` gets one task per case, at ``NO_FACES``; one with a
    ``max_cases`` budget only the first cases of each (family or set, n)."""
    settings = [(name, options_json(options)) for name in methods for options in method_settings(name, config)]
    warm_capable = {name: bool(all_methods()[name].supports_warm_start) for name in methods}
    budgets = {name: method_budget(name, config) for name in methods}
    free = {name: ignores_faces(name) for name in methods}
    grid = [(faces, pyramid) for faces in config["faces"] for pyramid in config["pyramids"]]
    # A plugin's cells run in workers that import it and are judged in workers that never do.
    own = {cls.name for cls in builtin_methods()} | {NULL_METHOD}
    tasks = []
    seen: set[str] = set()
    ordinal: dict[tuple[str, int], int] = {}
    for case in cases:
        documents = tuple(problem_to_dict(p) for p in case.problems)
        index = ordinal[(case.family, case.n)] = ordinal.get((case.family, case.n), -1) + 1
        for faces, pyramid in [*grid, NO_FACES]:
            for name, options in settings:
                if free[name] != ((faces, pyramid) == NO_FACES):
                    continue
                budget = budgets[name]
                if index >= budget.get("max_cases", index + 1) or case.n > budget.get("max_n", case.n):
                    continue
                warm = case.trajectory and config["warm_start"] and warm_capable[name]
                key = task_key(case, name, options, faces, pyramid, warm)
                if key in seen:  # the very same case reached twice (two n giving one fixed-n family)
                    continue
                seen.add(key)
                tasks.append(
                    CellTask(
                        key=key,
                        case=case.name,
                        family=case.family,
                        n=case.n,
                        mu=case.mu,
                        trajectory=case.trajectory,
                        problems=documents,
                        ids=case.ids,
                        method=name,
                        options=options,
                        faces=faces,
                        pyramid=pyramid,
                        warm=warm,
                        # Along a trajectory of one grasp a method may update its last build in place.
                        update=case.trajectory and config["warm_start"],
                        accuracy=config["accuracy"],
                        repeats=int(budget.get("repeats", config["repeats"])),
                        time_limit=float(budget.get("time_limit", config["time_limit"])),
                        max_timing_s=float(budget.get("max_timing_s", config["max_timing_s"])),
                        kill_grace_s=config["kill_grace_s"],
                        raw=name not in own,
                    )
                )
    return tasks


def reference_tasks(config: Mapping[str, Any], cases: list[CaseSpec], done: set[str]) -> list[RefsTask]:
    """One task per problem whose references are not stored yet: the exact cone once, the pyramid
    QP at every (faces, pyramid) of the sweep."""
    grid = [(faces, pyramid) for faces in config["faces"] for pyramid in config["pyramids"]]
    tasks, seen = [], set()
    for case in cases:
        for problem, pid in zip(case.problems, case.ids, strict=True):
            if pid in seen:
                continue
            seen.add(pid)
            needed = [(f, k) for f, k in grid if f"{pid}|{f}|{k}" not in done]
            exact_needed = f"{pid}|0|exact" not in done
            if needed or exact_needed:
                tasks.append(
                    RefsTask(
                        key=f"refs-{pid}",
                        problem=problem_to_dict(problem),
                        id=pid,
                        grid=tuple(needed),
                        exact=exact_needed,
                        time_limit=config["time_limit"],
                        repeats=0,
                    )
                )
    return tasks


# What may differ between a run and its resume: how many local workers share the cells (each row
# records its own worker_jobs) and the run's label. Every other key changes rows.
RESUME_FREE_KEYS = ("jobs", "name")


def row_keys(config: Mapping[str, Any]) -> list[str]:
    """The configuration keys a resumed run must agree on."""
    return [key for key in DEFAULTS if key not in RESUME_FREE_KEYS and key in config]
