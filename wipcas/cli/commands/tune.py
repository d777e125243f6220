"""``wipcas tune --config FILE --out TUNED.toml``: gains for the scenario's vehicle.

Designs every gain of the corrected controller from the nominal model by pole
placement (:mod:`wipcas.design.tune`), prints the linearisation, the requested poles and
the predicted poles of the closed loop as simulated, then simulates the tuned
scenario.  TUNED.toml (the same scenario with an explicit ``[controller]``) is
written only if that verification run settles; otherwise the exit code says why
(3 fell, 4 diverged, 5 did not settle) and nothing is written -- unless ``--keep-failed``
asks for the failed gains: then they go to ``TUNED.failed.toml`` (never to TUNED.toml),
headed "NOT verified", for inspection.
"""
from __future__ import annotations

NAME = "tune"
HELP = "design the controller gains for a scenario's vehicle and verify them by simulation"
ORDER = 15


def add_arguments(p) -> None:
    """The options of ``wipcas tune``: ``--config``, ``--out``, ``--variant``, ``--poles``,
    ``--yaw`` and ``--planner``."""
    p.add_argument("--config", required=True, help="scenario TOML file (any vehicle; gains ignored)")
    p.add_argument("--out", required=True,
                   help="tuned scenario TOML to write (new, or a file an earlier wipcas wrote)")
    p.add_argument("--variant", default=None,
                   help="controller variant to tune: corrected (pole placement) or lqr (Bryson's "
                        "rule); default: the scenario's [controller] variant. printed cannot be tuned")
    p.add_argument("--poles", default=None, metavar="A,B,C,D,E",
                   help="corrected: longitudinal poles as multiples of -omega0 (default 2,1,0.6,0.45,0.3)")
    p.add_argument("--yaw", type=float, default=None,
                   help="corrected: double pole of the yaw-rate loop, multiple of -omega0 (default 1)")
    p.add_argument("--keep-failed", action="store_true",
                   help="if the verification run does not settle, write the gains that failed to "
                        "OUT with .toml replaced by .failed.toml (headed 'NOT verified')")
    p.add_argument("--planner", type=float, default=None,
                   help="corrected: double pole of the lateral planner loop, multiple of -omega0 (default 0.5)")


def _spec(args):
    from wipcas.base.errors import UsageError
    from wipcas.design.tune import PoleSpec
    kw = {}
    if args.poles is not None:
        try:
            kw["longitudinal"] = tuple(float(v) for v in args.poles.split(","))
        except ValueError:
            raise UsageError(f"--poles = {args.poles!r}: five comma-separated numbers > 0") from None
    for name in ("yaw", "planner"):
        if getattr(args, name) is not None:
            kw[name] = getattr(args, name)
    try:
        return PoleSpec(**kw)
    except ValueError as err:
        raise UsageError(f"--poles/--yaw/--planner: {err}") from None


def failed_path(out) -> str:
    """Where ``--keep-failed`` writes: OUT with its .toml replaced by .failed.toml."""
    s = str(out)
    return (s[:-5] if s.endswith(".toml") else s) + ".failed.toml"


def run(args) -> int:
    """Design gains for the scenario's vehicle, print the predicted poles, verify them by
    simulation and write the tuned scenario; exit 3/4/5 (nothing written) when the
    verification run falls, diverges or does not settle."""
    from wipcas.sim.run import simulate
    from wipcas.io.config import load_scenario
    from wipcas.control import registry
    from wipcas.base.errors import UsageError
    from wipcas.cli.exitcodes import NOT_SETTLED, for_outcome
    from wipcas.base.interrupt import raise_if_interrupted
    from wipcas.sim.metrics import compute_metrics
    from wipcas.io.rundir import check_out_file, summary_line, write_text_atomic
    from wipcas.design import tune
    from wipcas.io.tuned import tuned_toml

    check_out_file(args.out)             # before the work, not after it
    spec = _spec(args)
    scenario = load_scenario(args.config, require_gains=False)
    family = registry.get(scenario.controller.variant if args.variant is None else args.variant,
                          "--variant")
    variant = family.name
    poles = family.tuning == "pole_placement"      # the only method --poles etc. steer
    if not poles and (args.poles, args.yaw, args.planner) != (None,) * 3:
        raise UsageError("--poles, --yaw and --planner place the corrected variant's poles; "
                         f"with --variant {variant} they do not apply"
                         + (" (the weights follow Bryson's rule, README)"
                            if family.tuning == "bryson" else ""))
    d = tune.design_for(scenario, spec, variant)
    lin = d.linearisation
    tuned = tune.tuned_scenario(scenario, d.gains, variant)
    predicted = tune.closed_loop_poles(tuned.controller, d.v_ref)

    print(f"wipcas tune: {scenario.name}, variant {variant}, {d.method}, on the nominal vehicle")
    print(f"  actuation: the vehicle's is {scenario.actuation.value}, the controller assumes "
          f"{tuned.controller.actuation.value}"
          + ("" if tuned.controller.actuation is scenario.actuation else " (a MISMATCH, as the file asks)"))
    zero = "none" if lin.speed_zero is None else f"{lin.speed_zero:.4g} 1/s"
    print(f"  linearised at upright straight-line motion (wip_subsystems): "
          f"df_theta/dtheta = {lin.a_theta:.4g} 1/s^2, omega0 = {lin.omega0:.4g} 1/s "
          f"(time constant sqrt(l_eff/g) = {1 / lin.omega0:.4g} s, l_eff = {lin.l_eff:.4g} m), "
          f"right-half-plane zero of tau_v -> v: {zero}")
    print(f"  reference speed v_ref = {d.v_ref:.4g} m/s (RMS of v_d over the run)"
          + (f", |xi(0)|^2 = {d.xi0_sq:.4g}" if poles else ""))
    for name, poles in d.requested.items():
        print(f"  requested poles, {name} (1/s): {tune.format_poles(poles)}")
    print(f"  predicted poles of the closed loop as simulated, linearised on the line at v_ref "
          f"(1/s): {tune.format_poles(predicted)}")
    print("  gains: " + ", ".join(f"{k} = {v:.6g}" for k, v in registry.gains_dict(d.gains).items()))

    result = simulate(tuned)
    raise_if_interrupted()
    m = compute_metrics(result)
    print(f"  verification run: {summary_line(m)}")
    if m["outcome"] != "settled":
        code = for_outcome(m["outcome"]) or NOT_SETTLED
        print(f"wipcas tune: verification FAILED ({m['outcome']}): the tuned gains do not settle "
              f"this scenario; {args.out} not written (try other --poles: faster ones follow a "
              "curving reference more closely, slower ones need less torque)")
        if args.keep_failed:
            failed = failed_path(args.out)
            out = write_text_atomic(failed, tuned_toml(tuned, d, m, source=str(args.config)),
                                    "toml", "tune")
            print(f"wrote the failed gains to {out} (--keep-failed; NOT verified)")
        return code
    text = tuned_toml(tuned, d, m, source=str(args.config))
    out = write_text_atomic(args.out, text, "toml", "tune")
    print(f"wrote {out}")
    return 0
