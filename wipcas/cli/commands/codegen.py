"""``wipcas codegen --config FILE --out DIR``: the firmware C for a scenario's vehicle.

Writes into DIR (atomically, with a manifest.json of sha256 sums): the
generated controller, plant and reference steps (double and genuine float,
:mod:`wipcas.cgen.firmware`), ``wip_controller_dims.h``, the firmware API
``wip_firmware.c/.h`` and ``wip_config_<name>.c/.h``: the scenario's nominal
parameters, gains, sample time and limits, validated against the ranges the
firmware checks at run time.  The controller C is the same for every vehicle of
one controller structure; only ``wip_config_<name>.c`` changes.

``gcc -std=c99 -O2 -Wall -Wextra -Werror -c DIR/*.c`` compiles it.  The firmware
guide (``wipcas/cgen/FIRMWARE.md``, installed with the package) is named on the last
line of the output.
"""
from __future__ import annotations

import shlex

NAME = "codegen"
HELP = "write the firmware C (controller, API, validated wip_config) for a scenario's vehicle"
ORDER = 40


def add_arguments(p) -> None:
    """The options of ``wipcas codegen``: ``--config``, ``--out``, ``--tau-max``, ``--dt``."""
    p.add_argument("--config", required=True, help="scenario TOML file (its vehicle, nominal model and gains)")
    p.add_argument("--out", required=True,
                   help="directory to write: new, empty, or an earlier codegen output that nobody changed "
                        "(its manifest.json lists exactly its files); replaced atomically")
    p.add_argument("--tau-max", type=float, default=None, metavar="N*m",
                   help="torque limit per wheel (default: [controller] torque_limit, which must then be set)")
    p.add_argument("--dt", type=float, default=None, metavar="S",
                   help="sample time of the firmware, s (default 1e-3)")


def command_line(args) -> str:
    """The command line recorded in the generated files' headers (shell-quoted)."""
    parts = ["wipcas", "codegen", "--config", str(args.config), "--out", str(args.out)]
    if args.tau_max is not None:
        parts += ["--tau-max", repr(args.tau_max)]
    if args.dt is not None:
        parts += ["--dt", repr(args.dt)]
    return shlex.join(parts)


def run(args) -> int:
    """Validate the scenario's firmware configuration, write the firmware C into ``--out``
    (atomically) and name the firmware guide. Returns 0; bad input raises UsageError."""
    from wipcas.cgen.config import DT_DEFAULT, firmware_config
    from wipcas.cgen import firmware_guide
    from wipcas.cgen.firmware import write_kit
    from wipcas.io.config import load_scenario
    from wipcas.base.errors import UsageError
    from wipcas.io.rundir import check_out_dir, staged_dir

    scenario = load_scenario(args.config)
    try:
        cfg = firmware_config(scenario, dt=DT_DEFAULT if args.dt is None else args.dt,
                              tau_max=args.tau_max)
    except ValueError as err:
        raise UsageError(f"{args.config}: {err}") from None
    check_out_dir(args.out)
    command = command_line(args)
    with staged_dir(args.out) as d:
        written = write_kit(d, scenario, cfg, command)
    ctrl = scenario.controller
    print(f"wipcas codegen: {scenario.name}: {len(written)} files in {args.out} "
          f"({ctrl.variant} controller, believed actuation {ctrl.actuation.value}, "
          f"dt = {cfg.dt:g} s, tau_max = {cfg.tau_max:g} N*m, c[{len(cfg.c)}])")
    print(f"wipcas codegen: the firmware guide (API, status codes, flags): {firmware_guide()}")
    return 0
