"""``python -m wipcas``: the command line (a SIGINT while it loads is also one line, exit 130)."""
import sys

try:
    from wipcas.cli.app import main
except KeyboardInterrupt:
    print("wipcas: interrupted (SIGINT)", file=sys.stderr)
    sys.exit(130)

sys.exit(main())
