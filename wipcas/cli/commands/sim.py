"""``wipcas sim --config FILE --out DIR``: run one scenario, write its run directory."""
from __future__ import annotations

NAME = "sim"
HELP = "run one scenario and write its run directory"
ORDER = 10


def add_arguments(p) -> None:
    """The options of ``wipcas sim``: ``--config``, ``--out`` and ``--format``."""
    from wipcas.plots.figures import FORMATS
    p.add_argument("--config", required=True,
                   help="scenario TOML file, or the name of a shipped one (`wipcas scenarios`)")
    p.add_argument("--out", required=True,
                   help="run directory to write (replaced atomically when the run is complete)")
    p.add_argument("--format", default="png", metavar="|".join(FORMATS + ("none",)),
                   help="figure format(s), comma-separated (default png, at 200 dpi); "
                        "none: no figures")
    p.add_argument("--animate", nargs="?", const="animation.gif", default=None, metavar="NAME",
                   help="also write an animation (top and side view) into the run directory: "
                        "NAME.gif, or NAME.mp4 if ffmpeg is installed (default name "
                        "animation.gif; off unless given)")


def check_animation(name):
    """The ``--animate`` file name, checked before the run: a bare name (no directory) ending
    in .gif or .mp4 (mp4 only with ffmpeg); UsageError otherwise.  None stays None."""
    from pathlib import PurePath
    from wipcas.base.errors import UsageError
    from wipcas.plots.animation import writer_for
    if name is None:
        return None
    text = str(name)
    if not text or PurePath(text).name != text or text in (".", ".."):
        raise UsageError(f"--animate = {text!r}: must be a file name inside the run directory "
                         "(no directory part), e.g. animation.gif")
    try:
        writer_for(PurePath(text))
    except ValueError as err:
        raise UsageError(str(err)) from None
    return text


def parse_formats(text: str) -> tuple[str, ...]:
    """The figure formats of ``--format`` (comma-separated, case-insensitive, duplicates
    dropped; ``none``: no figures); UsageError naming any unknown format."""
    from wipcas.base.errors import UsageError
    from wipcas.plots.figures import FORMATS
    fmts = tuple(f.strip().lower() for f in str(text).split(","))
    if fmts == ("none",):
        return ()
    bad = [f for f in fmts if f not in FORMATS]
    if bad or not fmts:
        raise UsageError(f"--format = {text!r}: each must be one of {list(FORMATS)}, "
                         "or none")
    return tuple(dict.fromkeys(fmts))


def run(args) -> int:
    """Simulate the scenario, write its run directory and print its summary line; returns
    the exit code of the run's outcome (0 settled or completed, 3 fell, 4 diverged)."""
    from wipcas.sim.run import simulate
    from wipcas.io.config import load_scenario
    from wipcas.cli.exitcodes import for_outcome
    from wipcas.base.interrupt import held_c_stderr, raise_if_interrupted
    from wipcas.io.rundir import check_out_dir, summary_line, write_run

    import wipcas.cgen.sil  # noqa: F401  (implementation = "firmware": registers the C writer)
    import wipcas.cgen.hil  # noqa: F401  (implementation = "qemu": registers the QEMU driver)

    formats = parse_formats(args.format)
    animation = check_animation(getattr(args, "animate", None))
    scenario = load_scenario(args.config)
    check_out_dir(args.out)            # before the run, not after it
    with held_c_stderr():
        result = simulate(scenario)
    raise_if_interrupted()             # a SIGINT inside CasADi must not become a result
    metrics = write_run(result, args.out, formats=formats, animation=animation)
    act, believed = scenario.actuation.value, scenario.controller.actuation.value
    # one line (the CLI contract): the summary, then the actuation assumed (issue 20, B2)
    print(summary_line(metrics) + f"; actuation {act}, controller assumes {believed}"
          + ("" if act == believed else " (a mismatch, as the scenario asks)"))
    return for_outcome(metrics["outcome"])
