"""The committed generated/ directory: reproducible, self-describing, and carrying the
verdicts of the derivation report that the rest of the project relies on."""
from __future__ import annotations

import json
import re
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import sympy as sp

ROOT = Path(__file__).resolve().parent.parent
GEN = ROOT / "generated"

FUNCTIONS = ["wip_plant", "wip_plant_printed", "wip_plant_body", "wip_matrices", "wip_matrices_printed",
             "wip_matrices_body", "wip_subsystems", "wip_subsystems_printed", "wip_subsystems_body",
             "wip_energy", "wip_wheel_rates", "wip_encoders", "wip_encoders_body", "wip_imu"]
INPUTS = {"wip_plant": ["x", "u", "p"], "wip_plant_printed": ["x", "u", "p"],
          "wip_plant_body": ["x", "u", "p"], "wip_imu": ["x", "xdot", "p", "h"]}
OUTPUTS = {
    "wip_plant": [("xdot", [7, 1])],
    "wip_matrices": [("M", [3, 3]), ("Vm", [3, 3]), ("G", [3, 1]), ("B", [3, 2])],
    "wip_subsystems": [(k, [1, 1]) for k in ("f_omega", "g_omega", "f_v", "g_v", "f_theta", "g_theta")],
    "wip_energy": [("T", [1, 1]), ("U", [1, 1])],
    "wip_wheel_rates": [("wheel_rates", [2, 1])],
    "wip_encoders": [("encoder_rates", [2, 1])],
    "wip_encoders_body": [("encoder_rates", [2, 1])],
    "wip_imu": [("gyro", [3, 1]), ("accel", [3, 1])],
}
for _n in ("wip_plant", "wip_matrices", "wip_subsystems"):
    OUTPUTS[_n + "_printed"] = OUTPUTS[_n]
    OUTPUTS[_n + "_body"] = OUTPUTS[_n]
# the argument orders, typed here independently of derive/export.py
ORDER = {
    "x": "x[7] = [x, y, phi, theta, v, omega, theta_dot]",
    "u": "u[2] = [tau_l, tau_r]",
    "p": "p[10] = [m_p, m_c, m_w, J_w, J_phi, J_c, r, l, d, g]",
    "xdot": "xdot[7] = dx/dt, same order as x",
    "h": "h = height of the IMU above the axle",
}
SIZES = {"x": 7, "u": 2, "p": 10, "xdot": 7, "h": 1}
#: the orders every generated file states (those of the plant's arguments)
PLANT_ORDER = {a: ORDER[a] for a in ("x", "u", "p")}
REPORT_KEYS = {"item", "equation", "printed", "derived", "verdict", "detail"}
#: verdicts on the paper, and "design" for records about wipcas's own modelling
VERDICTS = ("agrees", "differs", "not checkable", "design")


def _inputs(name):
    return INPUTS.get(name, ["x", "p"])


def _check_header_text(text, name, where):
    assert "make derive" in text, f"{where}: does not name `make derive`"
    assert f"SymPy {sp.__version__}" in text, f"{where}: no SymPy version"
    assert f"CasADi {ca.__version__}" in text, f"{where}: no CasADi version"
    if name is not None:
        pos = [text.find(ORDER[a]) for a in _inputs(name)]
        assert all(k >= 0 for k in pos), f"{where}: argument order missing for {name}"
        assert pos == sorted(pos), f"{where}: arguments not listed in call order"


# ------------------------------------------------------------------ reproducibility
@pytest.mark.slow
def test_generated_is_byte_identical_to_a_fresh_regeneration(derive_check):
    """`make check-generated`'s two checks (started early by conftest.py) exit 0."""
    returncode, output = derive_check
    print(output)
    assert returncode == 0, output
    assert "generated/ (but c/) is byte-identical" in output
    # `make derive` says what it is doing, stage by stage (issue 10)
    assert all(f"derive: [{k}/4] " in output for k in range(1, 5)), output
    assert "generated/c is byte-identical" in output


def _all_files():
    """Files of generated/ (Python's byte-code cache of its __init__.py left out)."""
    return sorted(p.relative_to(GEN).as_posix() for p in GEN.rglob("*")
                  if p.is_file() and "__pycache__" not in p.relative_to(GEN).parts)


def test_generated_contains_the_model_files():
    files = set(_all_files())
    want = ({f"{n}.casadi" for n in FUNCTIONS} | {f"c/{n}.c" for n in FUNCTIONS}
            | {f"c/{n}.h" for n in FUNCTIONS}
            | {"manifest.json", "derivation_report.json", "derivation_report.md"})
    assert want <= files, sorted(want - files)
    # every .casadi file is a function of the manifest, with its C next to it
    m = json.loads((GEN / "manifest.json").read_text())
    listed = {f["name"] for f in m["functions"]}
    assert {f[:-len(".casadi")] for f in files if f.endswith(".casadi")} == listed
    # C sources come with their header
    for f in files:
        if f.endswith(".c"):
            assert f[:-2] + ".h" in files, f


# ------------------------------------------------------------------ headers
@pytest.mark.parametrize("name", FUNCTIONS)
def test_casadi_file_header_is_appended_and_file_still_loads(name):
    path = GEN / f"{name}.casadi"
    text = path.read_text(encoding="ascii")
    # CasADi's serialisation must start the file ...
    assert not text.startswith("#")
    # ... and the descriptive block is the trailing run of '# ' lines
    tail, k = _trailing_comment_block(text)
    assert k > 0 and tail.count("\n") >= 4, "no trailing comment block"
    assert tail.startswith(f"# {name}:")
    _check_header_text(tail, name, path.name)
    f = ca.Function.load(str(path))
    assert f.name() == name
    assert f.name_in() == _inputs(name)
    assert [o for o, _ in OUTPUTS[name]] == f.name_out()
    # evaluates to finite numbers at the paper set
    p = np.array([3, 5, 1, 1.5, 1.5, 0.625, 0.5, 1, 1, 9.81])
    args = {"x": np.array([0.1, -0.2, 0.3, 0.2, 0.5, 0.4, -0.3]), "u": np.array([1.0, -0.5]), "p": p,
            "xdot": np.array([0.5, 0.1, 0.4, -0.3, 0.7, -0.2, 1.1]), "h": 0.3}
    outs = f(*[args[a] for a in f.name_in()])
    outs = outs if isinstance(outs, tuple) else (outs,)
    assert all(np.all(np.isfinite(np.array(o))) for o in outs)


@pytest.mark.parametrize("name", FUNCTIONS)
@pytest.mark.parametrize("ext", ["c", "h"])
def test_c_file_header(name, ext):
    path = GEN / "c" / f"{name}.{ext}"
    text = path.read_text(encoding="ascii")
    assert text.startswith("/*\n")
    header = text[: text.index("*/") + 2]
    assert header.splitlines()[1].startswith(f" * {name}:")
    _check_header_text(header, name, path.name)
    assert "Do not edit" in header


# derivation_report.json is a bare list of records with fixed keys (test_report_json_schema),
# so it is the one file that cannot carry a header block.
HEADERLESS = {"derivation_report.json"}


def _trailing_comment_block(text):
    """The run of '#' lines at the end of a .casadi file, and the index where it starts."""
    lines = text.rstrip("\n").split("\n")
    k = len(lines)
    while k > 0 and lines[k - 1].startswith("#"):
        k -= 1
    return "\n".join(lines[k:]), k


def _header_of(rel):
    text = (GEN / rel).read_text(encoding="utf-8", errors="replace")
    if rel.endswith(".casadi"):
        return _trailing_comment_block(text)[0]
    if rel.endswith((".c", ".h")):
        assert text.startswith("/*"), f"{rel}: does not start with a header comment"
        return text[: text.index("*/")]
    if rel.endswith(".md"):
        return text[: text.index("\n## ")]
    if rel == "manifest.json":
        return json.dumps({k: v for k, v in json.loads(text).items() if k != "functions"})
    return text[:2000]


@pytest.mark.parametrize("rel", [f for f in _all_files() if f not in HEADERLESS])
def test_every_generated_file_names_its_generator_and_versions(rel):
    head = _header_of(rel)
    assert "make derive" in head, f"{rel}: header does not name `make derive`"
    assert f"SymPy {sp.__version__}" in head and f"CasADi {ca.__version__}" in head, (
        f"{rel}: header does not record the SymPy and CasADi versions")


@pytest.mark.parametrize("rel", ["manifest.json", "derivation_report.md"])
def test_manifest_and_report_state_the_argument_order(rel):
    head = (GEN / rel).read_text()
    missing = [a for a, order in PLANT_ORDER.items() if order not in head]
    assert not missing, f"{rel} does not state the order of {missing}"


def test_manifest_orders():
    m = json.loads((GEN / "manifest.json").read_text())
    assert "make derive" in m["generated_by"]
    for a, order in PLANT_ORDER.items():
        assert m["orders"][a].startswith(order)


# ------------------------------------------------------------------ manifest
def test_manifest_lists_each_function_with_matching_signature():
    m = json.loads((GEN / "manifest.json").read_text())
    listed = [f["name"] for f in m["functions"]]
    assert sorted(listed) == sorted(FUNCTIONS) and len(listed) == len(set(listed))
    for entry in m["functions"]:
        f = ca.Function.load(str(GEN / f"{entry['name']}.casadi"))
        assert [i["name"] for i in entry["inputs"]] == f.name_in() == _inputs(entry["name"])
        for k, i in enumerate(entry["inputs"]):
            assert i["size"] == f.numel_in(k) == SIZES[i["name"]]
            assert list(f.size_in(k)) == [SIZES[i["name"]], 1]
            assert i["doc"].startswith(ORDER[i["name"]])
        assert [o["name"] for o in entry["outputs"]] == f.name_out()
        for k, o in enumerate(entry["outputs"]):
            assert o["shape"] == list(f.size_out(k))
        assert [(o["name"], o["shape"]) for o in entry["outputs"]] == \
            [(n, s) for n, s in OUTPUTS[entry["name"]]]
        assert entry["summary"]


# ------------------------------------------------------------------ derivation report
def _records():
    recs = json.loads((GEN / "derivation_report.json").read_text())
    assert isinstance(recs, list) and recs
    return recs


def test_report_json_schema():
    recs = _records()
    for r in recs:
        assert isinstance(r, dict) and set(r) == REPORT_KEYS, r.keys()
        assert all(isinstance(v, str) and v for k, v in r.items() if k != "detail"), r
        assert isinstance(r["detail"], str)
        assert r["verdict"] in VERDICTS, r
    pairs = [(r["item"], r["equation"]) for r in recs]
    assert len(pairs) == len(set(pairs)), "duplicate (item, equation) records"


# items the issue asks for, with the verdict each must have (a regression in derive/
# flips one of these)
EXPECTED = {
    ("M_bar", "Section 2.3"): "agrees",
    ("V_m", "Section 2.3"): "differs",
    ("G_bar", "Section 2.3"): "agrees",
    ("B_bar", "Section 2.3"): "differs",
    ("J_phi", "Section 2.3"): "agrees",
    ("m_v", "Section 2.3"): "agrees",
    ("f_omega", "(16)"): "differs",
    ("g_omega", "(16)"): "differs",
    ("f_v", "(17)"): "differs",
    ("g_v", "(17)"): "agrees",
    ("f_theta", "(18)"): "differs",
    ("g_theta", "(18)"): "agrees",
    ("theta'' with virtual input v'", "(37)"): "agrees",
    ("Omega", "(18)"): "agrees",
    ("J_theta", "(18)"): "agrees",
    ("Property 1 (derived)", "Section 2.3, Property 1"): "agrees",
    ("Property 1 (printed)", "Section 2.3, Property 1"): "agrees",
    ("Property 2 (derived V_m)", "Section 2.3, Property 2"): "agrees",
    ("Property 2 (printed V_m)", "Section 2.3, Property 2"): "differs",
    ("unforced energy balance (derived model)", "Section 2.3, Property 2"): "agrees",
    ("unforced energy balance (printed model)", "Section 2.3, Property 2"): "differs",
    ("wheel power z^T B tau (derived B_bar)", "Section 2.3"): "agrees",
    ("wheel power z^T B tau (printed B_bar)", "Section 2.3"): "differs",
    ("J_v implied by J_phi", "Section 6"): "differs",
    ("wheel inertia bound", "Section 6"): "differs",
    ("T_w", "(7)"): "agrees", ("T_c", "(8)"): "agrees", ("T_p", "(9)"): "agrees",
    ("U", "(10)"): "agrees", ("L", "(11)"): "agrees", ("S(q)", "(13)"): "agrees",
    ("constraint substitution order", "(11)-(13)"): "differs",
    # Sections 2.4-5 (issue 11): the findings each record must carry
    ("Euler-Lagrange equations with generalised forces", "(12)"): "agrees",
    ("tau_v = tau_l + tau_r", "(14)"): "agrees",
    ("tau_omega = -tau_l + tau_r", "(15)"): "agrees",
    ("posture error dynamics", "(20)"): "agrees",
    ("V1' along the posture errors", "(23)"): "differs",
    ("V1' with the planner (21)", "(24)"): "agrees",
    ("generic adaptive laws", "(35)-(36)"): "not checkable",
    ("sliding surface, as printed", "(38)"): "agrees",
    # issue 20, A1: (41)-(42), (52)-(53), (64)-(65) are definitions; the sign clash is on the chains
    ("minimum approximation errors, theta-subsystem", "(41)-(42)"): "not checkable",
    ("minimum approximation errors, v-subsystem", "(52)-(53)"): "not checkable",
    ("minimum approximation errors, omega-subsystem", "(64)-(65)"): "not checkable",
    # issue 20, A2 and A5
    ("composite law (60) with the f-hat adaptation (44), (55), linearised on a line",
     "(60), (44), (55), Remark 2"): "differs",
    ("printed yaw law (66) with (67) and the planner (21), linearised on a line",
     "(66)-(67), (21), (71)"): "differs",
    ("LaSalle step of Theorem 3.1", "Theorem 3.1 (after (24))"): "differs",
    ("T_w", "(7)"): "agrees",
    ("control law, theta-subsystem", "(43)"): "differs",
    ("adaptive law f-hat, theta-subsystem", "(44)"): "agrees",
    ("adaptive law g-hat, theta-subsystem", "(45)"): "agrees",
    ("Lyapunov function, theta-subsystem", "(46)"): "agrees",
    ("V' chain, theta-subsystem", "(47)"): "differs",
    ("V' in closed loop, theta-subsystem", "(48)"): "differs",
    ("velocity error dynamics", "(49)"): "differs",
    ("control law, v-subsystem", "(54)"): "differs",
    ("adaptive law f-hat, v-subsystem", "(55)"): "agrees",
    ("adaptive law g-hat, v-subsystem", "(56)"): "agrees",
    ("V' chain, v-subsystem", "(58)"): "differs",
    ("V' in closed loop, v-subsystem", "(59)"): "differs",
    ("yaw-rate error dynamics", "(61)"): "differs",
    ("control law, omega-subsystem", "(66)"): "differs",
    ("adaptive law f-hat, omega-subsystem", "(67)"): "agrees",
    ("adaptive law g-hat, omega-subsystem", "(68)"): "agrees",
    ("V' chain, omega-subsystem", "(70)"): "differs",
    ("regularised inverse of g-hat", "(72)"): "agrees",
    ("single sliding surface s = theta' + c theta + c_v e_v, linearised",
     "corrected controller (replaces (38) with (60))"): "design",
    ("B_bar, body-mounted motors (actuation = body)", "(12), Section 2.3"): "design",
}
# entrywise: only the gyroscopic/sign entries of V_m and the yaw row of B-bar differ
for _i in range(1, 4):
    for _j in range(1, 4):
        EXPECTED[(f"M_bar[{_i},{_j}]", "Section 2.3")] = "agrees"
        EXPECTED[(f"V_m[{_i},{_j}]", "Section 2.3")] = (
            "differs" if (_i, _j) in ((1, 2), (2, 1), (2, 2), (2, 3)) else "agrees")
    for _j in range(1, 3):
        EXPECTED[(f"B_bar[{_i},{_j}]", "Section 2.3")] = "differs" if _i == 2 else "agrees"


@pytest.mark.parametrize("key", sorted(EXPECTED), ids=lambda k: f"{k[0]} {k[1]}")
def test_report_item_and_verdict(key):
    recs = {(r["item"], r["equation"]): r for r in _records()}
    assert key in recs, f"report has no record for {key}"
    assert recs[key]["verdict"] == EXPECTED[key], recs[key]["detail"]


def test_report_details_carry_the_findings():
    recs = {(r["item"], r["equation"]): r for r in _records()}
    p2 = recs[("Property 2 (printed V_m)", "Section 2.3, Property 2")]["detail"]
    assert "4*l**2*m_p*thetadot*sin(2*theta)" in p2 and "2*l**2*m_p*omega*sin(2*theta)" in p2
    b = recs[("B_bar", "Section 2.3")]["detail"]
    assert "d/(2*r)" in b
    jv = recs[("J_v implied by J_phi", "Section 6")]["derived"]
    assert re.search(r"= -2 kg m\^2", jv), jv
    fv = recs[("f_v", "(17)")]["detail"]
    assert "omega**2" in fv and "sin(theta)" in fv


def test_report_md_agrees_with_json():
    text = (GEN / "derivation_report.md").read_text()
    recs = _records()
    rows = re.findall(r"^\| (.+?) \| (.+?) \| (\*\*differs\*\*|agrees|not checkable|design) \|$",
                      text, flags=re.M)
    assert len(rows) == len(recs)
    for (item, eq, verdict), r in zip(rows, recs):
        assert item.replace("\\|", "|") == r["item"] and eq == r["equation"]
        assert verdict.strip("*") == r["verdict"]
    n = {v: sum(r["verdict"] == v for r in recs) for v in VERDICTS}
    assert (f"{len(recs)} records: {len(recs) - n['design']} on the paper's equations "
            f"({n['agrees']} agree, **{n['differs']} differ**, {n['not checkable']} not checkable) "
            f"and {n['design']} design records") in text


def _numbers(equation):
    """Equation numbers named by an `equation` field: (49), (62)-(65) or (62)–(65)."""
    nums = set()
    for a, b in re.findall(r"\((\d+)\)(?:\s*[-\u2013]\s*\((\d+)\))?", equation):
        nums |= set(range(int(a), int(b or a) + 1))
    return nums


def test_report_covers_every_numbered_equation_7_to_72():
    """Issue 11: a record on the paper (not a design record) for every number (7)..(72)."""
    recs = _records()
    covered = set()
    for r in recs:
        if r["verdict"] != "design":
            covered |= _numbers(r["equation"])
    missing = sorted(set(range(7, 73)) - covered)
    assert not missing, f"no record for equations {missing}"
    assert all(r["detail"].strip() for r in recs)


def test_design_records_are_not_counted_as_agreements():
    recs = _records()
    design = [r for r in recs if r["verdict"] == "design"]
    assert design and all("(38)" not in r["equation"] or "corrected" in r["equation"] for r in design)
    printed38 = [r for r in recs if r["equation"] == "(38)"]
    assert printed38 and printed38[0]["verdict"] == "agrees" and "c_v" not in printed38[0]["printed"]


def test_report_findings_of_issue_11():
    recs = {(r["item"], r["equation"]): r for r in _records()}
    d = {k[1]: v["detail"] for k, v in recs.items()}
    assert "2*omega*x_e*y_e" in d["(23)"]
    assert "2*c*s*thetadot" in d["(48)"]
    assert "J_theta m_p l omega^2 sin(theta)/Omega" in d["(49)"]
    assert "drops the -v_c'" in d["(58)"]
    assert "factor 2 in g_omega" in d["(61)"]
    assert "printed twice" in d["(35)-(36)"] and "Xi = -s" in d["(35)-(36)"]
    assert "2*epsilon_f" in d["(41)-(42)"]


def test_report_findings_of_issue_20():
    recs = {(r["item"], r["equation"]): r for r in _records()}
    d = {k[1]: v["detail"] for k, v in recs.items()}
    for eq, chain in (("(41)-(42)", "(47)"), ("(52)-(53)", "(58)"), ("(64)-(65)", "(70)")):
        assert "Definitions" in d[eq] and chain in d[eq]
        assert "opposite sign of eps" in d[chain] or "sign opposite to" in d[chain]
    assert "Gamma3*lambda3*(A1*G_V - A2*G_T)/G_V" in d["(60), (44), (55), Remark 2"]
    assert "Hurwitz (slowest root" in d["(60), (44), (55), Remark 2"]
    assert "-Gamma5*lambda1*v_d**2 < 0" in d["(66)-(67), (21), (71)"]
    assert "omits the wheels' yaw inertia" in d["(7)"]
    assert "only negative semidefinite" in d["Theorem 3.1 (after (24))"]


def test_docs_state_the_report_count():
    """Every page that quotes the report's count (README.md, docs/*.md) quotes the regenerated
    one, and docs/faithfulness.md does (issue 20: the counts change together)."""
    recs = _records()
    n = {v: sum(r["verdict"] == v for r in recs) for v in VERDICTS}
    want = (f"{len(recs)} records: {len(recs) - n['design']} on the paper's equations "
            f"({n['agrees']} agree, {n['differs']} differ, {n['not checkable']} not checkable) "
            f"and {n['design']} design records")
    pattern = re.compile(r"\d+ records: \d+ on the paper's equations \(\d+ agree, \d+ differ, "
                         r"\d+ not checkable\) and \d+ design records")
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    found = {}
    for page in pages:
        if page.exists():
            text = " ".join(page.read_text().replace("**", "").split())
            found[page.relative_to(ROOT).as_posix()] = pattern.findall(text)
    assert want in found.get("docs/faithfulness.md", []), want
    stale = {p: q for p, qs in found.items() for q in qs if q != want}
    assert not stale, f"stale counts (want {want!r}): {stale}"
