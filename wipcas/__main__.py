"""``python -m wipcas``: the command line (a signal while it loads is also one line)."""
import sys

try:
    from wipcas.cli import main
except KeyboardInterrupt:           # before main() installed its handlers: only SIGINT can be it
    print("wipcas: interrupted (SIGINT); earlier results are unchanged", file=sys.stderr)
    sys.exit(130)

sys.exit(main())
