"""TOML scenario files -> validated :class:`~wipcas.sim.scenario.Scenario`.

Layout (every section optional except where stated)::

    name = "paper_corrected"          # default: the file's stem

    [vehicle]                         # the true vehicle (required)
    preset = "paper"                  # optional; without it all Params fields are required
    model = "derived"                 # "derived" (default) | "printed"
    actuation = "wheel"               # "wheel" (the paper's B-bar) | "body"; required unless the vehicle is the paper's
    m_p = 3.0                         # any Params field, overriding the preset
    [vehicle.geometry]                # or: masses and sizes instead of Params (then [vehicle]
    body_mass = 2.4                   # gives only model, actuation and g, all required but
                                      # model): wipcas.model.geometry.VehicleGeometry

    [controller]
    variant = "corrected"             # "corrected" (default) | "printed" | "lqr" | a plug-in
    k1 = 4.0                          # any field of the variant's gains, overriding its
                                      # defaults: Gains (printed, corrected) or LqrGains (lqr)
    torque_limit = 30.0               # N*m per wheel (default: none)
    actuation = "wheel"               # what the controller believes (default: [vehicle] actuation)
    implementation = "model"          # "model" (default) | "firmware": the generated C in the
    precision = "single"              # sampled loop, "single" (default) | "double" (docs/firmware-in-the-loop.md);
                                      # "qemu": its Cortex-M4F build under QEMU (wipcas sim only)

    [controller.nominal]              # what the controller believes; each key defaults
    m_p = 3.6                         # to the [vehicle] value (this is parameter mismatch)

    [controller.fuzzy]                # the fuzzy system (28)-(31) over (theta, theta_dot);
    centres = [[-0.52, 0.0, 0.52], [-0.52, 0.0, 0.52]]   # default: Section 6's, 5 sets of
    widths = [[0.13, 0.13, 0.13], [0.13, 0.13, 0.13]]   # width pi/24 per input (rad, rad/s)

    [trajectory]                      # required
    kind = "circle"                   # and that kind's keys (see wipcas.control.trajectory)
    radius = 2.0
    omega = 0.5
                                      # kind = "sequence": blend, heading and segments =
                                      # [{kind = "line", length = 2.0, speed = 0.5}, ...]
                                      # (wipcas.control.sequence, docs/trajectories-sequence.md)

    [initial]                         # Initial fields (default: Section 6)
    [sim]                             # SimOptions fields
    [noise]                           # sensor noise: std per state (theta = 0.002, ...),
                                      # seed, rate_hz (default: none)
    [push]                            # t (s, on the output grid), theta_dot (rad/s)
    [sensors]                         # IMU + encoders (wipcas.model.sensors.Sensors; all
                                      # fields required, one of each noise pair)
    [estimator]                       # kind = "complementary", crossover_hz (required with
                                      # [sensors], refused without)
    [motors]                          # the TRUE DC motors (MotorParams fields, L optional)
    delay_samples = 0                 # and the computation delay, 0 or 1 (required)
    [controller.motors]               # what the inverse motor model believes (each key
                                      # defaults to the [motors] value)
    [montecarlo]                      # only read by `wipcas mc`: n, seed, distribution, vary,
                                      # initial, sensor_noise, torque_limit (wipcas.studies.spec)

Every error is a :class:`ConfigError` naming the file, the full key, the value
and what is allowed.  :func:`scenario_to_toml` writes the resolved scenario back
in the same layout (loading it gives an equal Scenario).
"""
from __future__ import annotations

import json
import math
import os
import stat
from enum import Enum
import re
import tomllib
import unicodedata
import warnings
from dataclasses import fields
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from wipcas.base import validation
from wipcas.base.errors import ConfigError
from wipcas.io import shipped as scenario_files
from wipcas.control import registry
from wipcas.control.controllers import Controller
from wipcas.control.fuzzy import FuzzySystem
from wipcas.studies.spec import montecarlo_to_dict, parse_montecarlo
from wipcas.model.exported import STATE_NAMES, Actuation, PlantVariant
from wipcas.model import plausibility
from wipcas.model.params import PARAM_NAMES, Params
from wipcas.model.motors import MotorParams
from wipcas.model.sensors import NOISE_PAIRS, SENSOR_FIELDS, Sensors
from wipcas.control import estimator as estimator_module
from wipcas.control.estimator import EstimatorKind
from wipcas.model.geometry import VehicleGeometry, geometry_warnings, params_from_geometry
from wipcas.sim.scenario import (MAX_STEPS_LIMIT, CvodesMethod, Implementation, Initial,
                                 IntegratorKind, Noise, Precision, Push, Scenario, SimOptions)
from wipcas.control.trajectory import SegmentError, TrajectoryKind, make_trajectory

__all__ = ["ConfigError", "load_scenario", "scenario_from_dict", "scenario_to_dict",
           "scenario_to_toml"]

SECTIONS = ("name", "vehicle", "controller", "trajectory", "initial", "sim", "noise", "push",
            "sensors", "estimator", "motors", "montecarlo", "identify", "experiment")
#: sections read by one command only, and not part of the Scenario (wipcas.io.idconfig)
COMMAND_SECTIONS = ("identify", "experiment")
NOISE_NAMES = STATE_NAMES + ("seed", "rate_hz")
PUSH_NAMES = ("t", "theta_dot")
INITIAL_NAMES = tuple(f.name for f in fields(Initial))
SIM_NAMES = tuple(f.name for f in fields(SimOptions))
PRESETS = ("paper",)
#: ``[controller] gains``: "defaults" opts in to the family's default gains for any vehicle.
GAIN_SOURCES = ("defaults",)


class _UsedGains(Mapping):
    """{variant: the gains a scenario must give on a vehicle other than the paper's}, read
    from the registry (``ControllerFamily.required_gains``)."""

    def __getitem__(self, variant) -> tuple[str, ...]:
        fam = registry.find(variant)
        if fam is None:
            raise KeyError(variant)
        return fam.required_gains()

    def __iter__(self):
        return iter(registry.names())

    def __len__(self) -> int:
        return len(registry.names())


#: The gains each family's law needs (the others are carried but unused); from the registry.
USED_GAINS = _UsedGains()
#: The gain names of the built-in adaptive fuzzy families (printed, corrected).
GAIN_NAMES = registry.get("corrected").gain_names
MAX_FILE_BYTES = 1_000_000
MAX_NAME = 200
#: deepest nesting of arrays and inline tables ([ and { outside strings and comments) that
#: a scenario file may have; a real one has 2.  Checked before parsing: Python's TOML
#: parser recurses once per level, so 100,000 levels (200 kB) would exhaust the stack.
MAX_NESTING = 32


# --------------------------------------------------------------------------- checks
class _Ctx:
    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, value: Any, allowed: str) -> ConfigError:
        shown = "(missing)" if value is _MISSING else _show(value)
        return ConfigError(f"{self.source}: {key} = {shown}: {allowed}")

    def check(self, rule, key: str, value: Any, *args, **kw):
        """``rule(where, value, ...)`` of :mod:`wipcas.base.validation` for ``key`` of this
        file: a ConfigError naming the file and key, the value as TOML spells it."""
        return rule(f"{self.source}: {key}", value, *args, show=_show, error=ConfigError, **kw)

    def number(self, key: str, value: Any, rule: str = "positive") -> float:
        check = {"positive": validation.positive, "nonnegative": validation.nonnegative,
                 "finite": validation.finite}[rule]
        return self.check(check, key, value, type_note="; true/false and strings are not numbers")

    def integer(self, key: str, value: Any, minimum: int = 1, maximum: int | None = None) -> int:
        """An integer >= minimum (and <= maximum; default: fits in 64 bits)."""
        hi = 2**63 - 1 if maximum is None else maximum
        allowed = (f"must be an integer >= {minimum} (below 2^63)" if maximum is None
                   else f"must be an integer from {minimum} to {maximum:.0e}")
        return self.check(validation.integer, key, value, minimum, hi, allowed)

    def choice(self, key: str, value: Any, allowed: tuple[str, ...]) -> str:
        if not isinstance(value, str) or value not in allowed:
            raise self.fail(key, value, f"must be one of {list(allowed)}")
        return value

    def table(self, key: str, value: Any) -> dict:
        if not isinstance(value, dict):
            raise self.fail(key, value, "must be a table ([section])")
        return value

    def known(self, section: str, table: dict, allowed: tuple[str, ...]) -> None:
        for k in table:
            if k not in allowed:
                raise self.fail(f"{section}.{k}", table[k],
                                f"unknown key; allowed keys in {section} are {list(allowed)}")


_MISSING = object()


def _show(value: Any, limit: int = 60) -> str:
    if isinstance(value, dict):
        return "{...}"
    if isinstance(value, bool):
        return "true" if value else "false"
    text = json.dumps(value) if isinstance(value, str) else repr(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


# --------------------------------------------------------------------------- loading
def load_scenario(path: str | Path, require_gains: bool = True) -> Scenario:
    """Load and validate a TOML scenario file (ConfigError on any problem).

    ``require_gains=False`` (``wipcas tune``) accepts a vehicle other than the paper's
    without gains; see :func:`scenario_from_dict`.  ``path`` may also name a scenario
    shipped with wipcas (``paper``, ``vehicles/desktop``; :mod:`wipcas.io.shipped`)."""
    path, data = load_toml(path)
    return scenario_from_dict(data, source=str(path), default_name=path.stem,
                              require_gains=require_gains)


def load_toml(path: str | Path) -> tuple[Path, dict]:
    """(resolved path, parsed TOML) of a scenario file, with every check of
    :func:`load_scenario` on the file itself (size, encoding, nesting, syntax)."""
    if isinstance(path, bool) or not isinstance(path, (str, Path)):
        raise TypeError(f"load_scenario(path = {path!r}): expected the path of a TOML file "
                        "(str or pathlib.Path)")
    if str(path).strip() == "":
        raise ConfigError('--config = "": must name a scenario TOML file')
    path = scenario_files.resolve(path)
    raw = _read_bounded(path)
    if len(raw) > MAX_FILE_BYTES:
        raise ConfigError(f"{path}: more than {MAX_FILE_BYTES:,} bytes; a scenario file may "
                          f"have at most {MAX_FILE_BYTES:,}")
    if raw.startswith(b"\xef\xbb\xbf"):      # UTF-8 byte-order mark: harmless, drop it
        raw = raw[3:]
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        line = raw[:err.start].count(b"\n") + 1
        raise ConfigError(f"{path}: not UTF-8 text: byte 0x{raw[err.start]:02x} at line {line} "
                          "(save the file as UTF-8; TOML requires it)") from None
    depth, line, parts = nesting_depth(text)
    if depth > MAX_NESTING:
        raise ConfigError(f"{path}: arrays/inline tables nested {depth:,} deep (deeper than "
                          f"{MAX_NESTING} from line {line}); a scenario file may nest them at "
                          f"most {MAX_NESTING} deep")
    if parts > MAX_NESTING:        # a.b.c... = 1: nesting too (and quadratic in tomllib)
        raise ConfigError(f"{path}: a key or table header of {parts:,} dotted parts; a "
                          f"scenario file may have at most {MAX_NESTING} (e.g. [a.b] x = 1 has 2)")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML: {err}") from None
    except RecursionError:         # the nesting check above should make this unreachable
        raise ConfigError(f"{path}: nested too deeply for the TOML parser; a scenario file may "
                          f"nest arrays/inline tables at most {MAX_NESTING} deep") from None
    except ValueError as err:      # e.g. an integer literal beyond Python's digit limit
        raise ConfigError(f"{path}: not usable TOML: {err}") from None
    return path, data


_FILE_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a named pipe (FIFO)"),
               (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
               (stat.S_ISSOCK, "a socket"))


def _kind(mode: int) -> str:
    return next((name for test, name in _FILE_KINDS if test(mode)), "not a regular file")


def _is_stdin_pipe(st: os.stat_result) -> bool:
    """``st`` is this process's standard input, and that is a pipe (``... | wipcas sim
    --config /dev/stdin``)."""
    try:
        fd0 = os.fstat(0)
    except OSError:
        return False
    return stat.S_ISFIFO(st.st_mode) and (st.st_dev, st.st_ino) == (fd0.st_dev, fd0.st_ino)


def _refuse(path: Path, st: os.stat_result) -> None:
    """ConfigError unless ``st`` is a regular file, or standard input as a pipe."""
    if stat.S_ISREG(st.st_mode) or _is_stdin_pipe(st):
        return
    if stat.S_ISDIR(st.st_mode):
        raise ConfigError(f"{path}: is a directory, expected a scenario TOML file")
    raise ConfigError(f"{path}: is {_kind(st.st_mode)}, not a regular file; a scenario file must "
                      "be a regular file (or /dev/stdin when it is a pipe)")


def _read_bounded(path: Path) -> bytes:
    """At most MAX_FILE_BYTES + 1 bytes of the scenario file ``path``: a regular file, or
    standard input as a pipe.  Anything else (a FIFO, whose open or read would block until
    some writer comes, a device, a socket, a directory) is refused before it is read: it is
    stat'ed before it is opened, opened non-blocking, and fstat'ed again once open (so a
    file swapped for a FIFO in between is refused too)."""
    unreadable = (f"cannot read the scenario file: {{}}; nor is it the name of a shipped "
                  f"scenario ({', '.join(scenario_files.names())})")
    try:
        _refuse(path, os.stat(path))
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0))
    except ConfigError:
        raise
    except OSError as err:
        raise ConfigError(f"{path}: " + unreadable.format(err.strerror or err)) from None
    except ValueError as err:      # e.g. a NUL byte in the path
        raise ConfigError(f"{path!r}: not a usable path: {err}") from None
    try:
        _refuse(path, os.fstat(fd))
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)      # stdin as a pipe: wait for the writer, as before
        with os.fdopen(fd, "rb") as fh:
            fd = -1
            return fh.read(MAX_FILE_BYTES + 1)
    except OSError as err:
        raise ConfigError(f"{path}: " + unreadable.format(err.strerror or err)) from None
    finally:
        if fd >= 0:
            os.close(fd)


_NESTING_TOKENS = re.compile("|".join((
    r'"""(?:\\.|[^\\])*?"""',  # multi-line basic string (escapes inside)
    r"'''[\s\S]*?'''",              # multi-line literal string
    r'"(?:\\.|[^"\\\n])*"',            # basic string
    r"'[^'\n]*'",                     # literal string
    r"#[^\n]*",                         # comment
    r"[\[\]{}\n]",                       # what is counted, and line ends
    r"[\"']",                           # an unterminated quote: skipped, the parser reports it
)))


_KEY_SEGMENT = re.compile(r"(?:^|[{,])([^=\[\]{},\n]*)=", re.M)   # what precedes '=': a key
_HEADER = re.compile(r"^[ \t]*\[\[?([^\[\]\n]*)\]", re.M)          # [a.b] / [[a.b]]


def nesting_depth(text: str) -> tuple[int, int, int]:
    """(deepest nesting of arrays and inline tables, line where it first exceeds
    MAX_NESTING or 0, most dotted parts of one key or table header) of TOML ``text``,
    counting ``[``/``{`` and ``]``/``}`` outside strings and comments (a table header
    ``[a]``/``[[a]]`` counts 1-2 and closes on its line).  Linear in the text, no
    recursion; an unbalanced or unterminated text is left to the parser to report."""
    depth = deepest = 0
    line, first = 1, 0
    skeleton = []          # the text with every string as "s" and without comments
    pos = 0
    for m in _NESTING_TOKENS.finditer(text):
        tok = m.group()
        if tok in "[{":
            depth += 1
            if depth > deepest:
                deepest = depth
                if depth > MAX_NESTING and not first:
                    first = line
        elif tok in "]}":
            depth = max(depth - 1, 0)
        elif tok == "\n":
            line += 1
        elif tok[0] in "\"'#":
            line += tok.count("\n")
            skeleton += [text[pos:m.start()], "" if tok[0] == "#" else '"s"']
            pos = m.end()
    skeleton = "".join(skeleton) + text[pos:]
    parts = max((k.group(1).count(".") + 1 for rx in (_KEY_SEGMENT, _HEADER)
                 for k in rx.finditer(skeleton)), default=0)
    return deepest, first, parts


def scenario_from_dict(data: dict, source: str = "<config>",
                       default_name: str = "scenario", require_gains: bool = True) -> Scenario:
    """Validate a parsed TOML mapping and build the Scenario.

    The Section 6 gains are designed for the paper's vehicle.  For any other
    ``[vehicle]`` (``require_gains``), ``[controller]`` must give every gain its
    variant uses (``wipcas tune`` writes them), or opt in to the defaults with
    ``gains = "defaults"``; otherwise ConfigError tells the user to run ``wipcas tune``."""
    cx = _Ctx(source)
    for k in data:
        if k not in SECTIONS:
            raise cx.fail(k, data[k], f"unknown top-level key or section; allowed: {list(SECTIONS)}")
    name = data.get("name", default_name)
    if (not isinstance(name, str) or not name.strip() or len(name) > MAX_NAME
            or any(unicodedata.category(ch).startswith("C") for ch in name)):
        raise cx.fail("name", name, f"must be a non-empty string of at most {MAX_NAME} "
                      "printable characters (no newlines, tabs or other control characters)")

    if "vehicle" not in data:
        raise cx.fail("[vehicle]", _MISSING, "the section is required")
    vehicle, model, actuation = _vehicle(cx, cx.table("[vehicle]", data["vehicle"]))
    variant, gains, nominal, extra = _controller(
        cx, cx.table("[controller]", data.get("controller", {})), vehicle, actuation, require_gains)
    if "actuation" not in data["vehicle"] and vehicle != Params.paper():
        # issue 20, B2: wheel is the paper's idealisation (no reaction on the body), physically
        # impossible for a self-propelled robot; a robot of one's own must say which it has
        raise cx.fail("[vehicle].actuation", _MISSING,
                      "required for a vehicle that is not the paper's: \"wheel\" (the paper's "
                      "B-bar, no motor reaction on the body) or \"body\" (motors' stators on the "
                      "chassis, as on any self-propelled robot)")
    if vehicle != Params.paper():       # the paper's own numbers are in the derivation report
        slips = plausibility.unit_slips(vehicle)
        if slips:
            raise ConfigError(f"{cx.source}: [vehicle].{slips[0]}" + (
                f" (and {len(slips) - 1} more: {'; '.join(slips[1:])})" if len(slips) > 1 else ""))
        for msg in plausibility.check_plausible(vehicle):
            warnings.warn(f"{cx.source}: [vehicle].{msg}", plausibility.PlausibilityWarning,
                          stacklevel=3)
    if "trajectory" not in data:
        raise cx.fail("[trajectory]", _MISSING, "the section is required")
    trajectory = _trajectory(cx, cx.table("[trajectory]", data["trajectory"]))
    initial = _initial(cx, cx.table("[initial]", data.get("initial", {})))
    sim = _sim(cx, cx.table("[sim]", data.get("sim", {})))
    noise = _noise(cx, cx.table("[noise]", data.get("noise", {})))
    push = _push(cx, cx.table("[push]", data["push"])) if "push" in data else None
    montecarlo = (parse_montecarlo(cx, data["montecarlo"], lambda sec, t: _noise(cx, t, sec))
                  if "montecarlo" in data else None)
    code = {k: extra.pop(k) for k in ("implementation", "precision") if k in extra}
    ctrl_motors = extra.pop("motors", None)
    code.update(_sensor_sections(cx, data, ctrl_motors))
    try:
        scenario = Scenario(vehicle=vehicle, vehicle_model=model, **code,
                            controller=Controller.build(variant, nominal, gains, **extra),
                            trajectory=trajectory, initial=initial, sim=sim, name=name,
                            actuation=actuation, noise=noise, push=push, montecarlo=montecarlo)
        if montecarlo is not None:
            montecarlo.check_with(scenario)
        return scenario
    except ValueError as err:  # cross-section rules (push on the grid, noise period vs rk_step)
        raise ConfigError(f"{cx.source}: {err}") from None


def _params(cx: _Ctx, section: str, table: dict, base: Params | None) -> Params:
    values = {} if base is None else base.as_dict()
    for k in PARAM_NAMES:
        if k in table:
            values[k] = cx.number(f"{section}.{k}", table[k])
        elif base is None:
            raise cx.fail(f"{section}.{k}", _MISSING,
                          f"required (give all of {list(PARAM_NAMES)} or preset = \"paper\")")
    return Params(**values)


def _geo_key(msg: str) -> str:
    """'geometry.r = ...' (wipcas.model.geometry) -> '[vehicle.geometry].r = ...'."""
    return "[vehicle.geometry]." + msg[len("geometry."):] if msg.startswith("geometry.") else msg


def _vehicle_geometry(cx: _Ctx, t: dict) -> Params:
    """``[vehicle.geometry]``: masses and sizes instead of inertias (wipcas.model.geometry);
    [vehicle] then gives only model, actuation (required) and g."""
    clash = [k for k in ("preset",) + PARAM_NAMES if k in t and k != "g"]
    if clash:
        raise cx.fail(f"[vehicle].{clash[0]}", t[clash[0]], "not allowed with [vehicle.geometry] "
                      "(the geometry gives the masses, sizes and inertias; only g goes beside it)")
    for k in ("actuation", "g"):
        if k not in t:
            raise cx.fail(f"[vehicle].{k}", _MISSING, "required with [vehicle.geometry]")
    geo = cx.table("[vehicle.geometry]", t["geometry"])
    names = tuple(f.name for f in fields(VehicleGeometry))
    cx.known("[vehicle.geometry]", geo, names)
    missing = [k for k in names if k not in geo]
    if missing:
        raise cx.fail(f"[vehicle.geometry].{missing[0]}", _MISSING, f"required (give all of {list(names)})")
    try:
        geom = VehicleGeometry(**{k: cx.number(f"[vehicle.geometry].{k}", geo[k]) for k in names})
    except ValueError as err:
        raise ConfigError(f"{cx.source}: {_geo_key(str(err))}") from None
    for w in geometry_warnings(geom):
        warnings.warn(f"{cx.source}: {_geo_key(w)}", stacklevel=2)
    return params_from_geometry(geom, cx.number("[vehicle].g", t["g"]))


def _vehicle(cx: _Ctx, t: dict) -> tuple[Params, PlantVariant, Actuation]:
    cx.known("[vehicle]", t, ("preset", "model", "actuation", "geometry") + PARAM_NAMES)
    if "geometry" in t:
        params = _vehicle_geometry(cx, t)
        model = cx.choice("[vehicle].model", t.get("model", "derived"), ("derived",))
        actuation = cx.choice("[vehicle].actuation", t["actuation"], tuple(v.value for v in Actuation))
        return params, PlantVariant(model), Actuation(actuation)
    base = None
    if "preset" in t:
        cx.choice("[vehicle].preset", t["preset"], PRESETS)
        base = Params.paper()
    model = cx.choice("[vehicle].model", t.get("model", "derived"),
                      tuple(v.value for v in PlantVariant))
    params = _params(cx, "[vehicle]", t, base)
    actuation = cx.choice("[vehicle].actuation", t.get("actuation", "wheel"),
                          tuple(v.value for v in Actuation))
    return params, PlantVariant(model), Actuation(actuation)


def _controller(cx: _Ctx, t: dict, vehicle: Params, actuation: Actuation, require_gains: bool = True):
    variant = t.get("variant", "corrected")
    if not isinstance(variant, str) or registry.find(variant) is None:
        raise cx.fail("[controller].variant", variant,
                      f"must be one of {list(registry.names())} (the registered controller "
                      "families; a plug-in's module is named in WIPCAS_PLUGINS, docs/controllers.md)")
    # the keys of the chosen family's gains (its gains dataclass), the ones it needs
    family = registry.get(variant)
    cls = family.gains
    names = family.gain_names
    cx.known("[controller]", t, ("variant", "nominal", "fuzzy", "actuation", "torque_limit", "gains",
                                 "implementation", "precision", "motors") + names)
    defaults_ok = "gains" in t and cx.choice("[controller].gains", t["gains"], GAIN_SOURCES) == "defaults"
    # portable gains (lqr: K is designed from the nominal model of whatever vehicle) carry over
    missing = [k for k in family.required_gains() if k not in t]
    if require_gains and missing and not defaults_ok and vehicle != Params.paper():
        raise ConfigError(
            f"{cx.source}: [controller]: the vehicle is not the paper's and {missing} "
            "are not given; the Section 6 gains are designed for the paper's vehicle and do not "
            f"carry over. Run `wipcas tune --config {cx.source} --out TUNED.toml` to design "
            "gains for this vehicle (and use TUNED.toml), or set [controller] gains = "
            "\"defaults\" to use the Section 6 gains anyway")
    values = registry.gains_dict(family.default_gains())
    for k in names:
        if k in t:
            values[k] = cx.number(f"[controller].{k}", t[k])
    gains = cls(**values)
    nom = cx.table("[controller.nominal]", t.get("nominal", {}))
    cx.known("[controller.nominal]", nom, PARAM_NAMES)
    extra = {"actuation": Actuation(cx.choice("[controller].actuation",
                                               t.get("actuation", actuation.value),
                                               tuple(v.value for v in Actuation)))}
    if "torque_limit" in t:
        extra["torque_limit"] = cx.number("[controller].torque_limit", t["torque_limit"])
    for key, opt in (("implementation", Implementation), ("precision", Precision)):  # issue 17
        if key in t:
            extra[key] = opt(cx.choice(f"[controller].{key}", t[key], tuple(v.value for v in opt)))
    if "fuzzy" in t:
        extra["fuzzy"] = _fuzzy(cx, cx.table("[controller.fuzzy]", t["fuzzy"]))
    if "motors" in t:        # [controller.motors]: resolved against [motors] by the caller
        extra["motors"] = cx.table("[controller.motors]", t["motors"])
    return variant, gains, _params(cx, "[controller.nominal]", nom, vehicle), extra


#: the fuzzy system's inputs: the controllers evaluate xi(theta, theta_dot) (31)
FUZZY_INPUTS = ("theta", "theta_dot")
FUZZY_NAMES = ("centres", "widths")


def _fuzzy(cx: _Ctx, t: dict) -> FuzzySystem:
    """[controller.fuzzy]: centres and widths, one row per input (theta, theta_dot)."""
    cx.known("[controller.fuzzy]", t, FUZZY_NAMES)
    for k in FUZZY_NAMES:
        if k not in t:
            raise cx.fail(f"[controller.fuzzy].{k}", _MISSING,
                          f"required; [controller.fuzzy] needs {list(FUZZY_NAMES)}")
        rows = t[k]
        if not isinstance(rows, list) or len(rows) != len(FUZZY_INPUTS) \
                or not all(isinstance(r, list) for r in rows):
            raise cx.fail(f"[controller.fuzzy].{k}", rows,
                          f"must be {len(FUZZY_INPUTS)} arrays of numbers, one per input "
                          f"{list(FUZZY_INPUTS)} (one number per fuzzy set)")
    try:
        return FuzzySystem(centres=t["centres"], widths=t["widths"])
    except ValueError as err:           # shapes, non-finite values, widths <= 0, spacing
        raise ConfigError(f"{cx.source}: [controller.fuzzy].{err}") from None


_TRAJ_KEY = re.compile(r"key '([^']+)'")


def _trajectory(cx: _Ctx, t: dict):
    kinds = tuple(k.value for k in TrajectoryKind)
    if "kind" not in t:
        raise cx.fail("[trajectory].kind", _MISSING, f"required; one of {list(kinds)}")
    kind = cx.choice("[trajectory].kind", t["kind"], kinds)
    keys = {k: v for k, v in t.items() if k != "kind"}
    try:
        return make_trajectory(kind, **keys)
    except SegmentError as err:      # e.g. [trajectory].segments[2].radius = -1.0: must be ...
        shown = "(missing)" if err.missing else _show(err.value)
        raise ConfigError(f"{cx.source}: [trajectory].{err.where} = {shown}: "
                          f"{err.allowed}") from None
    except ValueError as err:
        m = _TRAJ_KEY.search(str(err))
        key = m.group(1) if m else None
        where = f"[trajectory].{key}" if key else "[trajectory]"
        value = t.get(key, _MISSING) if key else "{...}"
        raise ConfigError(f"{cx.source}: {where} = "
                          f"{'(missing)' if value is _MISSING else _show(value)}: {err}") from None


def _initial(cx: _Ctx, t: dict) -> Initial:
    cx.known("[initial]", t, INITIAL_NAMES)
    values = {k: cx.number(f"[initial].{k}", v, "finite") for k, v in t.items()}
    if "theta" in values:
        cx.check(validation.upright, "[initial].theta", t["theta"])
    return Initial(**values)


def _sim(cx: _Ctx, t: dict) -> SimOptions:
    cx.known("[sim]", t, SIM_NAMES)
    values: dict[str, Any] = {}
    for k, v in t.items():
        if k == "integrator":
            values[k] = IntegratorKind(cx.choice("[sim].integrator", v,
                                                 tuple(i.value for i in IntegratorKind)))
        elif k == "method":
            values[k] = CvodesMethod(cx.choice("[sim].method", v, tuple(m.value for m in CvodesMethod)))
        elif k == "settle_dwell_s":
            values[k] = cx.number(f"[sim].{k}", v, "nonnegative")
        elif k == "max_steps":
            values[k] = cx.integer("[sim].max_steps", v, maximum=MAX_STEPS_LIMIT)
        else:
            values[k] = cx.number(f"[sim].{k}", v)
    try:
        return SimOptions(**values)
    except ValueError as err:  # cross-field rules (dt_out <= t_end, rk_step divides dt_out)
        raise ConfigError(f"{cx.source}: {str(err).replace('sim.', '[sim].')}") from None


def _noise(cx: _Ctx, t: dict, section: str = "[noise]") -> Noise:
    cx.known(section, t, NOISE_NAMES)
    values: dict[str, Any] = {}
    for k, v in t.items():
        if k == "seed":
            values[k] = cx.integer(f"{section}.seed", v, minimum=0)
        elif k == "rate_hz":
            values[k] = cx.number(f"{section}.rate_hz", v)
        else:
            values[k] = cx.check(validation.noise_std, f"{section}.{k}", v,
                                 type_note="; true/false and strings are not numbers")
    return Noise(**values)


MOTOR_NAMES = tuple(f.name for f in fields(MotorParams))
#: [motors] keys: MotorParams fields and the loop's computation delay
MOTORS_KEYS = MOTOR_NAMES + ("delay_samples",)


def _motor_params(cx: _Ctx, section: str, t: dict, base: dict | None) -> MotorParams:
    """MotorParams from a table: every field required (L optional) unless ``base`` gives it."""
    values = {} if base is None else dict(base)
    for k in MOTOR_NAMES:
        if k in t:
            values[k] = cx.number(f"{section}.{k}", t[k], "nonnegative" if k in
                                  ("b", "tau_c", "L") else "positive")
        elif base is None and k != "L":
            raise cx.fail(f"{section}.{k}", _MISSING,
                          f"required ({section} needs {[n for n in MOTOR_NAMES if n != 'L']}, "
                          "L (H) optional)")
    try:
        return MotorParams(**values)
    except ValueError as err:
        raise ConfigError(f"{cx.source}: {str(err).replace('motors.', section + '.', 1)}") from None


def _estimator(cx: _Ctx, t: dict):
    """[estimator]: ``kind`` and that kind's dataclass fields (all required)."""
    classes = estimator_classes()
    kinds = tuple(k.value for k in classes)
    if "kind" not in t:
        raise cx.fail("[estimator].kind", _MISSING, f"required; one of {list(kinds)}")
    kind = EstimatorKind(cx.choice("[estimator].kind", t["kind"], kinds))
    cls = classes[kind]
    names = tuple(f.name for f in fields(cls))
    cx.known("[estimator]", t, ("kind",) + names)
    values = {}
    for f in fields(cls):
        if f.name not in t:
            raise cx.fail(f"[estimator].{f.name}", _MISSING,
                          f"required for kind = {kind.value!r} (its fields: {list(names)})")
        v = t[f.name]
        values[f.name] = (cx.number(f"[estimator].{f.name}", v, "finite")
                          if not isinstance(v, (list, dict, str)) else v)
    try:
        return cls(**values)
    except (ValueError, TypeError) as err:
        raise ConfigError(f"{cx.source}: [estimator]: {err}") from None


def estimator_classes() -> dict:
    """{EstimatorKind: its frozen config dataclass}: every dataclass of
    :mod:`wipcas.control.estimator` (and of modules it registers) with a ``kind``."""
    import dataclasses
    import sys
    out = {}
    mods = {estimator_module}
    for builders in estimator_module._KINDS.values():
        mods.add(sys.modules[builders[0].__module__])
    for mod in mods:
        for obj in vars(mod).values():
            if (isinstance(obj, type) and dataclasses.is_dataclass(obj)
                    and isinstance(getattr(obj, "kind", None), EstimatorKind)):
                out[obj.kind] = obj
    return out


def _sensors(cx: _Ctx, t: dict) -> Sensors:
    cx.known("[sensors]", t, SENSOR_FIELDS)
    values: dict[str, Any] = {}
    pairs = dict(NOISE_PAIRS)
    alt = {**pairs, **{v: k for k, v in pairs.items()}}
    for k in SENSOR_FIELDS:
        key = f"[sensors].{k}"
        if k not in t:
            if k in alt:
                if alt[k] not in t:
                    raise cx.fail(key, _MISSING, f"give {k} or {alt[k]} (exactly one)")
                values[k] = None
                continue
            raise cx.fail(key, _MISSING, f"required ([sensors] needs all of "
                          f"{[n for n in SENSOR_FIELDS if n not in pairs.values()]}, and one "
                          "of each noise pair: gyro_noise or gyro_noise_density, accel_noise "
                          "or accel_noise_density)")
        v = t[k]
        if k in ("gyro_bias", "accel_bias"):
            if not isinstance(v, list) or len(v) != 3:
                raise cx.fail(key, v, "must be 3 numbers [x, y, z] in the body frame")
            values[k] = tuple(cx.number(key, x, "finite") for x in v)
        elif k == "encoder_cpr":
            values[k] = cx.integer(key, v, minimum=1, maximum=2**31 - 1)
        elif k == "seed":
            values[k] = cx.integer(key, v, minimum=0)
        elif k == "imu_height":
            values[k] = cx.number(key, v, "finite")
        elif k in ("gyro_bias_walk",) or k in alt:
            values[k] = cx.number(key, v, "nonnegative")
        else:
            values[k] = cx.number(key, v)
    try:
        return Sensors(**values)
    except ValueError as err:
        raise ConfigError(f"{cx.source}: {str(err).replace('sensors.', '[sensors].')}") from None


def _sensor_sections(cx: _Ctx, data: dict, ctrl_motors: dict | None) -> dict:
    """The Scenario fields of [sensors], [estimator], [motors] and [controller.motors]."""
    out: dict[str, Any] = {}
    if "sensors" in data:
        out["sensors"] = _sensors(cx, cx.table("[sensors]", data["sensors"]))
    if "estimator" in data:
        out["estimator"] = _estimator(cx, cx.table("[estimator]", data["estimator"]))
    if "motors" in data:
        t = cx.table("[motors]", data["motors"])
        cx.known("[motors]", t, MOTORS_KEYS)
        if "delay_samples" not in t:
            raise cx.fail("[motors].delay_samples", _MISSING,
                          "required: 0, or 1 (a one-sample computation delay)")
        out["delay_samples"] = cx.integer("[motors].delay_samples", t["delay_samples"], 0, 1)
        true = _motor_params(cx, "[motors]", t, None)
        out["motors"] = true
        if ctrl_motors is not None:
            cx.known("[controller.motors]", ctrl_motors, MOTOR_NAMES)
            base = {f.name: getattr(true, f.name) for f in fields(MotorParams)}
            believed = _motor_params(cx, "[controller.motors]", ctrl_motors, base)
            if believed != true:
                out["controller_motors"] = believed
    elif ctrl_motors is not None:
        raise cx.fail("[controller.motors]", "{...}", "not allowed without [motors]")
    return out


def _push(cx: _Ctx, t: dict) -> Push:
    cx.known("[push]", t, PUSH_NAMES)
    for k in PUSH_NAMES:
        if k not in t:
            raise cx.fail(f"[push].{k}", _MISSING, f"required; [push] needs {list(PUSH_NAMES)}")
    return Push(t=cx.number("[push].t", t["t"]),
                theta_dot=cx.number("[push].theta_dot", t["theta_dot"], "finite"))


# --------------------------------------------------------------------------- dumping
def scenario_to_dict(sc: Scenario) -> dict:
    """The resolved scenario as a TOML-shaped dict (everything explicit, no preset; the
    fuzzy system as ``[controller.fuzzy]`` centres and widths)."""
    ctrl = sc.controller
    limit = {} if math.isinf(ctrl.torque_limit) else {"torque_limit": ctrl.torque_limit}
    if sc.implementation is not Implementation.MODEL:   # the default is not written (issue 17)
        limit.update(implementation=sc.implementation.value, precision=sc.precision.value)
    extra = {"noise": {f.name: getattr(sc.noise, f.name) for f in fields(Noise)}}
    if sc.push is not None:
        extra["push"] = {"t": sc.push.t, "theta_dot": sc.push.theta_dot}
    if sc.sensors is not None:
        extra["sensors"] = sc.sensors.as_dict()
        extra["estimator"] = {"kind": sc.estimator.kind.value,
                              **{f.name: getattr(sc.estimator, f.name)
                                 for f in fields(sc.estimator)}}
    ctrl_extra = {}
    if sc.motors is not None:
        extra["motors"] = {**_motor_dict(sc.motors), "delay_samples": sc.delay_samples}
        if sc.controller_motors is not None:
            ctrl_extra["motors"] = _motor_dict(sc.controller_motors)
    if sc.montecarlo is not None:
        extra["montecarlo"] = montecarlo_to_dict(sc.montecarlo)
    return {
        "name": sc.name,
        "vehicle": {"model": sc.vehicle_model.value, "actuation": sc.actuation.value,
                    **sc.vehicle.as_dict()},
        "controller": {"variant": ctrl.variant, "actuation": ctrl.actuation.value,
                       **limit, **registry.gains_dict(ctrl.gains), "nominal": ctrl.nominal.as_dict(),
                       "fuzzy": {"centres": [list(r) for r in ctrl.fuzzy.centres],
                                 "widths": [list(r) for r in ctrl.fuzzy.widths]}, **ctrl_extra},
        "trajectory": {"kind": sc.trajectory.kind.value, **dict(sc.trajectory.keys),
                       **({"segments": [seg.as_dict() for seg in sc.trajectory.segments]}
                          if sc.trajectory.segments else {})},
        "initial": {f.name: getattr(sc.initial, f.name) for f in fields(Initial)},
        "sim": {f.name: (v.value if isinstance(v := getattr(sc.sim, f.name), Enum) else v)
                for f in fields(SimOptions)},
        **extra,
    }


def _motor_dict(mp: MotorParams) -> dict:
    return {f.name: getattr(mp, f.name) for f in fields(MotorParams) if getattr(mp, f.name) is not None}


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write non-finite float {v!r} to TOML")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):       # an inline table (trajectory segments); keys are bare names
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _toml_table(header: str, table: dict, out: list[str]) -> None:
    out.append(f"\n[{header}]")
    subs = []
    for k, v in table.items():
        if isinstance(v, dict):
            subs.append((k, v))
        else:
            out.append(f"{k} = {_toml_value(v)}")
    for k, v in subs:
        _toml_table(f"{header}.{k}", v, out)


def scenario_to_toml(sc: Scenario) -> str:
    """TOML text of the resolved scenario; ``load_scenario`` of it gives an equal Scenario."""
    d = scenario_to_dict(sc)
    out = ["# Resolved scenario written by wipcas (all values explicit).",
           f"name = {_toml_value(d.pop('name'))}"]
    for section, table in d.items():
        _toml_table(section, table, out)
    return "\n".join(out) + "\n"
