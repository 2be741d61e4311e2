"""The `dronelight` command: one parser, subcommands registered by the painter and reader packages.

It lives in `reader` because reader is the downstream package (it may import painter, never the reverse).
Bad input anywhere ends in one line on stderr and exit code 2.
"""
from __future__ import annotations

import argparse
import os
import sys

# OpenCV and its FFmpeg print their own warnings on stderr; our errors say it in one line instead.
os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

from painter.errors import InputError


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error in one line (and exit 2), naming the subcommand."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from painter.commands import flight, fly, gesture, paint, sitl

    from .commands import demo, desk, evaluate, station, video

    parser = _Parser(prog="dronelight", description="Drone light-painting as a rescue signal.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    for module in (gesture, flight, fly, sitl, paint, video, station, demo, evaluate, desk):
        module.register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    name = f"dronelight {args.command}"
    try:
        return int(args.func(args) or 0)
    except InputError as e:
        print(f"{name}: error: {e}", file=sys.stderr)
        return 2
    except (OSError, MemoryError) as e:
        print(f"{name}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # a bug: one line, unless debugging
        if os.environ.get("DRONELIGHT_DEBUG"):
            raise
        print(f"{name}: internal error: {e.__class__.__name__}: {e} (set DRONELIGHT_DEBUG=1 for a traceback)",
              file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
