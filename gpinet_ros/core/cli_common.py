"""What every command line shares: the `--set` option and one error / exit-code convention.

Exit codes of gpinet-register, gpinet-odometry, gpinet-eval, gpinet-train and
gpinet-make-data: 0 done; 1 ran, but the registration was rejected (gpinet-register) or no
scan could be registered (gpinet-odometry); 2 bad input, arguments or config, said in one line
on stderr (``PROG: error: ...``); 130 interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any, Callable, Iterable


def add_set_option(parser: argparse.ArgumentParser, example: str = 'nsm.k1=40') -> None:
    """`--set SECTION.FIELD=VALUE` (repeatable) into args.set; values parse as YAML scalars."""
    parser.add_argument('--set', action='append', default=[], metavar='SECTION.FIELD=VALUE',
                        help=f'override a config field, e.g. --set {example} (repeatable)')


def parse_sets(texts: Iterable[str]) -> dict[str, Any]:
    """{'nsm.k1': 40, ...} from `--set` texts; ValueError for one without '='."""
    from .config import parse_override

    return dict(parse_override(text) for text in texts)


def fail(prog: str, message: str, code: int = 2) -> int:
    """Print one line `PROG: error: message` on stderr and return `code`."""
    text = ' '.join(str(message).split()) or 'failed'
    print(f'{prog}: error: {text}', file=sys.stderr)
    return code


def run_command(prog: str, body: Callable[[], int],
                interrupted: str = 'interrupted') -> int:
    """Run a command's body: a ValueError (bad input, arguments or config) becomes one line
    and exit code 2, Ctrl-C one line and 130; anything else is a bug and keeps its traceback."""
    try:
        return body()
    except ValueError as exc:
        return fail(prog, str(exc))
    except KeyboardInterrupt:
        print(f'{prog}: {interrupted}', file=sys.stderr)
        return 130
