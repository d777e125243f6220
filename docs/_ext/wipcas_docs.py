"""Sphinx extension of the wipcas documentation: pages generated from the code.

At ``builder-inited`` it writes, into ``docs/reference/`` (not committed; ``make docs``
removes it first):

- ``scenario-file.md``: every key of every scenario-file section with its default and
  what is allowed, *in the loader's own words*: each key is fed a few bad values
  through :func:`wipcas.io.config.scenario_from_dict` and the "what is allowed" part
  of the error is quoted.  The keys are the ones the loader itself lists as allowed
  (the "unknown key" error), the defaults are those of a loaded minimal scenario
  written back by :func:`wipcas.io.config.scenario_to_dict`, the meanings are the
  field docstrings of the dataclass behind the section.  Nothing is typed in twice,
  so the page cannot drift from the validation.
- ``cli.md``: ``wipcas --help`` and each subcommand's ``--help`` (from
  :func:`wipcas.cli.app.build_parser`) and the exit codes (``wipcas.cli.exitcodes.HELP``).
- ``layers.md``: the layer table of ``tests/test_layering.py`` (``LAYERS``).
- ``api/*.md``: one autodoc page per subpackage, listing every public module
  (:func:`public_modules`).

:func:`public_modules` and :func:`public_names` are also used by ``tests/test_docs.py``,
which checks that every public name of the API reference has a docstring.
"""
from __future__ import annotations

import ast
import copy
import importlib
import inspect
import os
import pkgutil
import re
import textwrap
from dataclasses import fields, is_dataclass
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1]
ROOT = DOCS.parent
OUT = DOCS / "reference"

# --------------------------------------------------------------------------- API modules
#: modules that are not part of the public API: the aliases of the old flat paths and the
#: entry points (``python -m wipcas``, ``python -m wipcas.cgen``).
NOT_API = ("wipcas._compat", "wipcas.__main__", "wipcas.cgen.__main__")


def public_modules() -> list[str]:
    """Every public module of wipcas: the package, its subpackages and their modules,
    without a name part starting with ``_`` and without :data:`NOT_API`.  Sorted."""
    import wipcas
    names = ["wipcas"]
    for info in pkgutil.walk_packages(wipcas.__path__, "wipcas."):
        parts = info.name.split(".")
        if any(p.startswith("_") for p in parts) or info.name in NOT_API:
            continue
        names.append(info.name)
    return sorted(names)


def _defined_here(mod, name: str) -> bool:
    obj = getattr(mod, name, None)
    return getattr(obj, "__module__", None) == mod.__name__


def public_names(modname: str) -> list[str]:
    """The public names of module ``modname``: its ``__all__`` if it has one, else every
    module-level function and class defined in it whose name does not start with ``_``.
    For the top package, its lazy exports (``wipcas.__all__``) are listed by
    ``docs/api/index.md`` instead, and this returns []."""
    mod = importlib.import_module(modname)
    if modname == "wipcas":
        return []
    if hasattr(mod, "__all__"):
        return list(mod.__all__)
    return sorted(n for n, obj in vars(mod).items()
                  if not n.startswith("_") and (inspect.isfunction(obj) or inspect.isclass(obj))
                  and _defined_here(mod, n))


def public_members(cls) -> list[str]:
    """Public methods and properties defined on class ``cls`` itself (not inherited, not
    dataclass or Enum machinery)."""
    out = []
    for n, obj in vars(cls).items():
        if n.startswith("_"):
            continue
        if isinstance(obj, (staticmethod, classmethod)):
            obj = obj.__func__
        if inspect.isfunction(obj) or isinstance(obj, property):
            out.append(n)
    return sorted(out)


def missing_docstrings() -> list[str]:
    """``module.name`` (and ``module.Class.member``) of every public name of the API
    reference without a docstring of its own."""
    bad = []
    for modname in public_modules():
        mod = importlib.import_module(modname)
        if not (mod.__doc__ or "").strip():
            bad.append(modname)
        for name in public_names(modname):
            obj = getattr(mod, name)
            if inspect.isclass(obj) or inspect.isfunction(obj):
                doc = obj.__dict__.get("__doc__") if inspect.isclass(obj) else obj.__doc__
                if not (doc or "").strip() or _generated_dataclass_doc(obj, doc):
                    bad.append(f"{modname}.{name}")
            if inspect.isclass(obj):
                for m in public_members(obj):
                    member = vars(obj)[m]
                    if isinstance(member, (staticmethod, classmethod)):
                        member = member.__func__
                    doc = member.__doc__
                    if not (doc or "").strip():
                        bad.append(f"{modname}.{name}.{m}")
    return bad


def _generated_dataclass_doc(obj, doc) -> bool:
    """The dataclass decorator's text ``Name(field: type, ...)`` is not documentation."""
    return is_dataclass(obj) and doc is not None and doc.startswith(f"{obj.__name__}(")


def _api_pages() -> dict[str, str]:
    mods = public_modules()
    groups: dict[str, list[str]] = {}
    for m in mods:
        parts = m.split(".")
        if len(parts) >= 2:
            groups.setdefault(parts[1], []).append(m)
    pages = {}
    for pkg, members in sorted(groups.items()):
        head = importlib.import_module(f"wipcas.{pkg}")
        first = (head.__doc__ or "").strip().split("\n\n")[0].replace("\n", " ")
        lines = [f"# `wipcas.{pkg}`", "", first, ""]
        for m in members:
            # members: __all__ if the module has one, else autodoc's public members
            # (defined in the module; imported names are documented in their own module)
            lines += [f"## `{m}`", "", "```{eval-rst}", f".. automodule:: {m}",
                      "   :members:", "```", ""]
        pages[pkg] = "\n".join(lines)
    return pages


# --------------------------------------------------------------------------- scenario file
_BASE = {"vehicle": {"preset": "paper"},
         "trajectory": {"kind": "circle", "radius": 2.0, "omega": 0.5}}
_PROBES = ("?", -1, 0, 0.5, 1.5, 1e300, True, [1.0], {"a": 1})
#: a complete [sensors], [estimator], [motors] (scenarios/small_robot_sensors.toml's)
_SENSOR_SECTIONS = {
    "sensors": {"imu_rate_hz": 1000.0, "imu_height": 0.15, "gyro_noise_density": 8.7e-05,
                "accel_noise_density": 0.0039, "gyro_bias": [0.0, 0.0, 0.0],
                "gyro_bias_walk": 0.0, "accel_bias": [0.0, 0.0, 0.0], "gyro_range": 8.73,
                "accel_range": 39.2, "encoder_cpr": 1920, "encoder_rate_hz": 1000.0, "seed": 1},
    "estimator": {"kind": "complementary", "crossover_hz": 0.5},
    "motors": {"R": 2.2, "k_t": 0.0104, "N": 30.0, "eta": 0.8, "V_bat": 12.0, "i_max": 3.0,
               "b": 0.0001, "tau_c": 0.01, "w_c": 0.5, "delay_samples": 1}}
_HINT = re.compile(r" \((?:got |nan and inf|this integer|true/false)[^)]*\)")


def _config():
    from wipcas.io import config
    return config


def _error(data) -> str | None:
    config = _config()
    try:
        config.scenario_from_dict(data, source="F")
    except config.ConfigError as err:
        return str(err)
    return None


def _with(section: str | None, key: str, value, base=None) -> dict:
    d = copy.deepcopy(_BASE if base is None else base)
    if section is None:
        d[key] = value
        return d
    path = section.split(".")
    t = d
    for p in path:
        t = t.setdefault(p, {})
    t[key] = value
    return d


def _allowed_keys(section: str, base=None) -> list[str]:
    msg = _error(_with(section, "__probe__", 1, base)) or ""
    m = re.search(r"allowed keys in \[[^\]]*\] are (\[.*\])$", msg)
    if m:
        return ast.literal_eval(m.group(1))
    raise RuntimeError(f"docs: cannot read the keys of [{section}] from the loader's error: {msg!r}")


def _rules(section: str | None, key: str, base=None, probes=_PROBES) -> list[str]:
    """What the loader says is allowed for ``[section].key`` (distinct sentences)."""
    full = key if section is None else f"[{section}].{key}"
    out = []
    for v in probes:
        msg = _error(_with(section, key, v, base))
        if msg is None:
            continue
        m = re.match(rf"^F: {re.escape(full)}(?:\.\w+)? = (.*)$", msg)
        if not m or ": " not in m.group(1):
            continue          # a rule of another key (cross-field); listed under Limits
        rule = _HINT.sub("", m.group(1).split(": ", 1)[1]).strip()
        if rule.startswith(("must", "unknown", "required", "not allowed")) and rule not in out:
            out.append(rule)
    return out


def _field_docs(cls) -> dict[str, str]:
    """Attribute docstrings of a dataclass (the string after each field), by field name."""
    docs = {}
    for klass in reversed(cls.__mro__):
        if klass is object:
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError):
            continue
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for a, b in zip(body, body[1:]):
            if (isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name)
                    and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant)
                    and isinstance(b.value.value, str)):
                docs[a.target.id] = " ".join(b.value.value.split())
    return docs


def _layout_comments() -> dict[tuple[str, str], str]:
    """(section, key) -> comment of the layout block in ``wipcas.io.config``'s docstring."""
    out, section = {}, ""
    for line in (_config().__doc__ or "").splitlines():
        s = line.strip()
        m = re.match(r"^\[([a-z_.]+)\]\s*(?:#\s*(.*))?$", s)
        if m:
            section = m.group(1)
            out[(section, "")] = m.group(2) or ""
            continue
        m = re.match(r"^([A-Za-z_]\w*)\s*=\s*[^#]*#\s*(.*)$", s)
        if m:
            out[(section, m.group(1))] = m.group(2)
        elif s.startswith("#") and out and section:
            last = list(out)[-1]
            out[last] = (out[last] + " " + s.lstrip("# ")).strip()
    return out


def _cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _fmt_default(v) -> str:
    if v is None:
        return "(none)"
    if isinstance(v, str):
        return f'`"{v}"`'
    if isinstance(v, float):
        return f"`{v!r}`"
    return f"`{v}`"


def _table(rows, header) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_cell(c) for c in r) + " |" for r in rows]
    return lines + [""]


def _resolved(base=None) -> dict:
    config = _config()
    sc = config.scenario_from_dict(copy.deepcopy(_BASE if base is None else base))
    return sc, config.scenario_to_dict(sc)


def _section_rows(section, keys, defaults, docs, comments, base=None, skip=()):
    rows = []
    for k in keys:
        if k in skip:
            continue
        rules = _rules(section, k, base) or ["any value of this kind"]
        meaning = docs.get(k) or comments.get((section, k), "")
        rows.append((f"`{k}`", _fmt_default(defaults.get(k)) if k in defaults else "",
                     "; ".join(rules), meaning))
    return rows


def scenario_reference() -> str:
    """The scenario-file reference page (Markdown)."""
    config = _config()
    from wipcas.model.params import Params
    comments = _layout_comments()
    sc, resolved = _resolved()
    head = ["key", "default", "allowed (the loader's words)", "meaning"]
    L = ["# Scenario file reference", "",
         "```{note}",
         "Generated from the code by `docs/_ext/wipcas_docs.py` at every docs build: the keys",
         "are those the loader accepts, the *allowed* column quotes the loader's own error",
         "messages for bad values, the defaults are those of a loaded minimal scenario",
         "(`preset = \"paper\"`, a circle), and the meanings are the docstrings of the",
         "dataclass fields behind each section. See [Scenario files](../guide/scenario-files.md)",
         "for how the sections fit together.",
         "```", ""]
    top = _rules(None, "zz")[0]
    L += ["## Top level", "", f"Allowed: {top.split('allowed: ')[-1]}.", ""]
    L += _table([("`name`", "the file's stem", "; ".join(_rules(None, "name", probes=(1, "", "a\nb"))),
                  "name of the scenario (run directories, headers)")], head)
    for section, obj in (("vehicle", sc.vehicle), ("controller", sc.controller.gains),
                         ("initial", sc.initial), ("sim", sc.sim), ("noise", sc.noise)):
        keys = _allowed_keys(section)
        cls = type(obj)
        docs = _field_docs(cls)
        defaults = dict(resolved.get(section, {}))
        if section == "vehicle":
            defaults = {k: v for k, v in defaults.items() if k in ("model", "actuation")}
            docs = {**docs, **{k: f"{docs.get(k, '')} Default with `preset = \"paper\"`: "
                               f"`{getattr(Params.paper(), k)!r}`; without a preset it is required."
                               for k in docs}}
        L += [f"## `[{section}]`", ""]
        intro = comments.get((section, ""), "")
        if cls.__doc__ and not cls.__doc__.startswith(cls.__name__ + "("):
            intro = (intro + ". " if intro else "") + " ".join(cls.__doc__.split())
        if intro:
            L += [intro, ""]
        if section == "controller":
            L += ["The gain keys depend on `variant`; the table below is for the default "
                  f"variant (`{resolved['controller']['variant']}`, gains class "
                  f"`{cls.__name__}`). The other variants' gain keys follow it.", ""]
            defaults.pop("nominal", None)
        L += _table(_section_rows(section, keys, defaults, docs, comments,
                                  skip=("nominal",)), head)
        if section == "controller":
            from wipcas.control.controllers import ControllerVariant
            for variant in ControllerVariant:
                if variant.value == resolved["controller"]["variant"]:
                    continue
                b = copy.deepcopy(_BASE)
                b["controller"] = {"variant": variant.value}
                vsc, vres = _resolved(b)
                gcls = type(vsc.controller.gains)
                gkeys = [k for k in _allowed_keys("controller", b) if k not in keys]
                common = [k for k in _allowed_keys("controller", b) if k in keys
                          and k in {f.name for f in fields(gcls)}]
                L += [f"### `variant = \"{variant.value}\"` (gains class `{gcls.__name__}`)", ""]
                if common and not gkeys and gcls is cls:
                    L += ["Same keys as above; defaults: "
                          + ", ".join(f"`{k}` = `{vres['controller'][k]!r}`"
                                      for k in common) + ".", ""]
                    continue
                gdocs = _field_docs(gcls)
                L += _table(_section_rows("controller", gkeys + common, vres["controller"],
                                          gdocs, comments, base=b), head)
            nkeys = _allowed_keys("controller.nominal")
            L += ["## `[controller.nominal]`", "",
                  (comments.get(("controller.nominal", ""), "") + ". Keys: "
                   + ", ".join(f"`{k}`" for k in nkeys) + " (as in `[vehicle]`): "
                   + "; ".join(_rules("controller.nominal", nkeys[0])) + "."), ""]
    # trajectory: the kinds and, per kind, the loader's own list of keys
    kinds = ast.literal_eval(re.search(r"one of (\[.*\])", _rules("trajectory", "kind")[0]).group(1))
    L += ["## `[trajectory]`", "", "Required. `kind` is one of "
          + ", ".join(f"`{k}`" for k in kinds) + "; each kind takes its own keys:", ""]
    rows = []
    for kind in kinds:
        msg = _error({"vehicle": {"preset": "paper"}, "trajectory": {"kind": kind, "__probe__": 1}})
        m = re.search(r"allowed keys: (.*)$", msg or "")
        rows.append((f"`{kind}`", m.group(1) if m else (msg or "")))
    L += _table(rows, ["kind", "keys (the loader's words)"])
    # push
    keys = _allowed_keys("push", {**_BASE, "push": {"t": 1.0, "theta_dot": 0.1}})
    from wipcas.sim.scenario import Push
    L += ["## `[push]`", "", " ".join((Push.__doc__ or "").split()), ""]
    pbase = {**copy.deepcopy(_BASE), "push": {"t": 1.0, "theta_dot": 0.1}}
    L += _table([(f"`{k}`", "required", "; ".join(_rules("push", k, pbase)), "")
                 for k in keys], head)
    # [sensors], [estimator], [motors] (issue 16): every key required (the one of each noise
    # pair, L optional), so the probes run against a complete set of the three sections
    from wipcas.control.estimator import Complementary
    from wipcas.model.motors import MotorParams
    from wipcas.model.sensors import Sensors
    sbase = {**copy.deepcopy(_BASE), **copy.deepcopy(_SENSOR_SECTIONS)}
    for section, cls in (("sensors", Sensors), ("estimator", Complementary),
                         ("motors", MotorParams)):
        keys = _allowed_keys(section, sbase)
        docs = {**_field_docs(cls), "kind": "the estimator kind (wipcas.control.estimator)",
                "delay_samples": "0, or 1: the duty computed at sample k is applied at k + 1"}
        L += [f"## `[{section}]`", "", (comments.get((section, ""), "") + ".").strip(), ""]
        L += _table([(f"`{k}`", "optional" if k == "L" else "required",
                      "; ".join(_rules(section, k, sbase)), docs.get(k, "")) for k in keys], head)
    L += ["## `[controller.motors]`", "", (comments.get(("controller.motors", ""), "")
                                          + ". Keys: those of `[motors]` but `delay_samples`."), ""]
    # montecarlo
    mbase = {**copy.deepcopy(_BASE), "montecarlo": {}}
    msc, mres = _resolved(mbase)
    spec = msc.montecarlo
    mdocs = _field_docs(type(spec))
    keys = _allowed_keys("montecarlo", mbase)
    L += ["## `[montecarlo]`", "", (comments.get(("montecarlo", ""), "") + ".").strip(), ""]
    rows = []
    for k in keys:
        probes = _PROBES
        if k == "vary":
            probes = ({"m_p": v} for v in ("?", 1.5, 0))
            probes = tuple(probes) + ({"zz": 0.1},)
        elif k == "initial":
            probes = ({"theta": [0.2, 0.1]}, {"theta": [-2.0, 2.0]}, {"theta": 1}, {"zz": [0, 1]})
        elif k == "sensor_noise":
            probes = ({"seed": 1}, {"theta": -1}, "?")
        rules = _rules("montecarlo", k, mbase, probes)
        default = mres["montecarlo"].get(k) if k in mres["montecarlo"] else None
        rows.append((f"`{k}`", _fmt_default(default), "; ".join(rules), mdocs.get(k, "")))
    L += _table(rows, head)
    # sections read by one command only (not part of the Scenario): their keys, as the
    # command's own parser lists them
    L += _command_sections()
    # limits: the named bounds of the validation
    from wipcas.sim import scenario as S
    from wipcas.studies import spec as M
    L += ["## Limits", "",
          "Bounds on what a scenario may ask for (named constants of the code):", ""]
    rows = [("file size", f"{config.MAX_FILE_BYTES:,} bytes", "wipcas.io.config.MAX_FILE_BYTES"),
            ("nesting of arrays / inline tables, dotted parts of a key",
             f"{config.MAX_NESTING}", "wipcas.io.config.MAX_NESTING"),
            ("length of `name`", f"{config.MAX_NAME} characters", "wipcas.io.config.MAX_NAME"),
            ("output points t_end / dt_out", f"{S.MAX_OUTPUT_POINTS:,}",
             "wipcas.sim.scenario.MAX_OUTPUT_POINTS"),
            ("`[sim] rtol`", f"{S.RTOL_RANGE[0]:g} to {S.RTOL_RANGE[1]:g}", "wipcas.sim.scenario.RTOL_RANGE"),
            ("`[sim] atol`", f"{S.ATOL_RANGE[0]:g} to {S.ATOL_RANGE[1]:g}", "wipcas.sim.scenario.ATOL_RANGE"),
            ("`[sim] max_steps`", f"{S.MAX_STEPS_LIMIT:.0e}", "wipcas.sim.scenario.MAX_STEPS_LIMIT"),
            ("runs of one study", f"{M.MAX_RUNS:,}", "wipcas.studies.spec.MAX_RUNS")]
    L += _table(rows, ["what", "at most", "defined as"])
    return "\n".join(L)


def _command_sections() -> list[str]:
    """``[identify]``, ``[experiment]``, ...: the sections of ``COMMAND_SECTIONS`` (read by one
    subcommand, ignored by ``wipcas sim``), with the keys their parser accepts (its "unknown
    key" error for a probe file)."""
    import tempfile
    config = _config()
    parsers = {}
    try:
        from wipcas.io import idconfig
        sc = config.scenario_from_dict(copy.deepcopy(_BASE))
        parsers = {"identify": lambda path: idconfig.identify_spec(path, sc),
                   "experiment": idconfig.experiment_section}
    except ImportError:
        pass
    L = []
    for section in getattr(config, "COMMAND_SECTIONS", ()):
        L += [f"## `[{section}]`", "",
              f"Read only by `wipcas {section}` (ignored by `wipcas sim`); what each key means: "
              f"the *{section}* feature guide.", ""]
        parse = parsers.get(section)
        if parse is None:
            continue
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "probe.toml"
            path.write_text('[vehicle]\npreset = "paper"\n[trajectory]\nkind = "circle"\n'
                            f'radius = 2.0\nomega = 0.5\n[{section}]\n__probe__ = 1\n')
            try:
                parse(path)
                msg = ""
            except config.ConfigError as err:
                msg = str(err)
        m = re.search(r"allowed keys in \[[^\]]*\] are (\[.*\])$", msg)
        if not m:
            raise RuntimeError(f"docs: cannot read the keys of [{section}] from its parser: {msg!r}")
        L += ["Keys: " + ", ".join(f"`{k}`" for k in ast.literal_eval(m.group(1))) + ".", ""]
    return L


# --------------------------------------------------------------------------- CLI
def exit_code_rows() -> list[tuple[int, str]]:
    """(code, meaning) of ``wipcas.cli.exitcodes.HELP`` (what ``wipcas --help`` prints)."""
    from wipcas.cli import exitcodes
    rows = []
    for line in exitcodes.HELP.splitlines():
        m = re.match(r"^\s+(\d+)\s+(.*)$", line)
        if m:
            rows.append((int(m.group(1)), m.group(2).strip()))
    return rows


def cli_reference() -> str:
    """The command-line reference page (Markdown)."""
    from wipcas.cli import app
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100"          # argparse wraps at the terminal width: fix it
    try:
        parser = app.build_parser()
        sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
        L = ["# Command-line reference", "",
             "```{note}", "Generated at every docs build from `wipcas.cli.app.build_parser()` "
             "(the `--help` of each subcommand) and `wipcas.cli.exitcodes.HELP`.", "```", "",
             "## Exit codes", ""]
        L += _table([(f"`{c}`", m) for c, m in exit_code_rows()], ["code", "meaning"])
        L += ["## `wipcas`", "", "```text", parser.format_help().rstrip(), "```", ""]
        for name, p in sub.choices.items():
            L += [f"## `wipcas {name}`", "", "```text", p.format_help().rstrip(), "```", ""]
        return "\n".join(L)
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old


# --------------------------------------------------------------------------- layers
def layers() -> dict[str, int]:
    """``LAYERS`` of tests/test_layering.py (read with ast; the test is the authority)."""
    tree = ast.parse((ROOT / "tests" / "test_layering.py").read_text())
    for node in tree.body:
        targets = ([node.target] if isinstance(node, ast.AnnAssign)
                   else getattr(node, "targets", []))
        if any(isinstance(t, ast.Name) and t.id == "LAYERS" for t in targets):
            return ast.literal_eval(node.value)
    raise RuntimeError("docs: tests/test_layering.py has no LAYERS table")


def layers_page() -> str:
    """The layer table (Markdown), lowest layer first."""
    table = layers()
    by_rank: dict[int, list[str]] = {}
    for name, rank in table.items():
        by_rank.setdefault(rank, []).append(name)
    rows = []
    for rank in sorted(by_rank):
        for name in by_rank[rank]:
            mod = f"wipcas.{name}" if name != "top" else "wipcas"
            try:
                doc = (importlib.import_module(mod).__doc__ or "").strip().split("\n\n")[0]
            except ImportError:
                doc = ""
            where = ("`wipcas/__init__.py`, `__main__.py`, `_compat.py`" if name == "top"
                     else f"`{mod}`")
            rows.append((str(rank), where, " ".join(doc.split())))
    L = ["# Layer table", "", "```{note}",
         "Generated at every docs build from `LAYERS` in `tests/test_layering.py`, the test "
         "that enforces the order.", "```", "",
         "A module imports only its own subpackage and strictly lower ranks; packages of "
         "one rank do not import each other.", ""]
    L += _table(rows, ["rank", "package", "what it holds (its docstring)"])
    return "\n".join(L)


# --------------------------------------------------------------------------- Sphinx
def exports_table() -> str:
    """The top package's exports (``wipcas.__all__``) and where each is defined (Markdown)."""
    import wipcas
    rows = []
    for name in wipcas.__all__:
        if name == "__version__":
            rows.append(("`__version__`", "{mod}`wipcas.base.version`"))
            continue
        obj = getattr(wipcas, name)
        where = obj.__name__ if inspect.ismodule(obj) else obj.__module__
        rows.append((f"`wipcas.{name}`", f"{{mod}}`{where}`"))
    return "\n".join(_table(rows, ["name", "defined in"]))


def modules_table() -> str:
    """Every public module with the first sentence of its docstring (Markdown)."""
    rows = []
    for m in public_modules():
        doc = " ".join((importlib.import_module(m).__doc__ or "").strip().split("\n\n")[0].split())
        rows.append((f"{{mod}}`{m}`", doc))
    return "\n".join(_table(rows, ["module", "what it is"]))


def write_pages(out: Path = OUT) -> list[Path]:
    """Write the generated pages (``docs/reference/``, ``docs/api/generated/``); returns
    their paths."""
    api = DOCS / "api" / "generated"
    for d in (out, api):
        d.mkdir(parents=True, exist_ok=True)
    pages = {out / "scenario-file.md": scenario_reference(), out / "cli.md": cli_reference(),
             out / "layers.md": layers_page(), out / "exports.md": exports_table(),
             out / "modules.md": modules_table(),
             out / "exit-codes.md": "\n".join(_table([(f"`{c}`", m) for c, m in exit_code_rows()],
                                                   ["code", "meaning"]))}
    pages.update({api / f"{k}.md": v for k, v in _api_pages().items()})
    for path, text in pages.items():
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
    return list(pages)


def feature_guides_page(docs: Path = DOCS) -> str:
    """A toctree of the pages other parts of the project add as ``docs/<topic>.md`` or
    ``docs/guides/<topic>.md`` (a glob that is never empty: with no such page yet the
    page says so instead of failing the build)."""
    found = sorted(p for p in [*docs.glob("*.md"), *(docs / "guides").glob("*.md")]
                   if p.name not in ("index.md", "README.md"))
    L = ["# Feature guides", "",
         "One page per feature, each added as `docs/<topic>.md` (or `docs/guides/<topic>.md`); "
         "this list is the glob of those files at build time.", ""]
    if not found:
        return "\n".join(L + ["(No feature guide yet.)", ""])
    L += ["```{toctree}", ":maxdepth: 1", ""]
    L += ["/" + p.relative_to(docs).with_suffix("").as_posix() for p in found]
    return "\n".join(L + ["```", ""])


_LITERAL = re.compile(r"(``.*?``)")


def escape_docstring(app, what, name, obj, options, lines) -> None:
    """``autodoc-process-docstring``: wipcas's docstrings write |x| for an absolute value
    and never mean an RST substitution: escape ``|`` outside literals and literal blocks."""
    in_block, block_indent = False, 0
    for i, line in enumerate(lines):
        indent = len(line) - len(line.lstrip())
        if in_block:
            if line.strip() and indent <= block_indent:
                in_block = False
            else:
                continue
        parts = _LITERAL.split(line)
        lines[i] = "".join(p if p.startswith("``") else re.sub(r"(?<!\\)\|", r"\\|", p)
                           for p in parts)
        if line.rstrip().endswith("::"):
            in_block, block_indent = True, indent


def _builder_inited(app) -> None:
    write_pages()
    path = OUT / "feature-guides.md"
    text = feature_guides_page()
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


def setup(app):
    """Sphinx entry point."""
    app.connect("builder-inited", _builder_inited)
    app.connect("autodoc-process-docstring", escape_docstring)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
