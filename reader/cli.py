"""The `dronelight` command: one parser, subcommands registered by the painter and reader packages.

It lives in `reader` because reader is the downstream package (it may import painter, never the reverse).
Bad input anywhere ends in one line on stderr and exit code 2.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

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


#: the arguments each command writes to; every other path argument is read
OUTPUTS = {"plan": ("out",), "plot": ("out",), "fly": ("log",), "render": ("out",), "composite": ("out",),
           "gesture train": ("out",), "gesture combine": ("out",), "gesture synth": ("out",),
           "train-reader": ("out",), "evaluate": ("report",), "demo": ("out",)}
#: commands whose output is a folder (every other output is one file)
FOLDER_OUTPUTS = ("gesture synth", "evaluate", "demo")
#: commands whose output is a model with its JSON card written beside it (NAME.json)
MODEL_OUTPUTS = ("gesture train", "gesture combine", "train-reader")


def _paths(value) -> list[Path]:
    values = value if isinstance(value, (list, tuple)) else [value]
    return [Path(v) for v in values if isinstance(v, (str, Path)) and str(v)]


def check_arguments(command: str, args: argparse.Namespace) -> None:
    """Checks every command shares, before it starts (so bad input changes nothing): numbers are finite,
    seeds are not negative, and no output is one of the command's inputs (nor a model's card)."""
    import math

    for key, value in vars(args).items():
        flag = "--" + key.replace("_", "-")
        if isinstance(value, float) and not math.isfinite(value):
            raise InputError(f"{flag} must be a finite number, got {value}")
        if key == "seed" and isinstance(value, int) and value < 0:
            raise InputError(f"--seed must be >= 0, got {value}")
    outputs = OUTPUTS.get(command, ())
    inputs = {q.resolve(): key for key, value in vars(args).items() if key not in outputs and key != "func"
              for q in _paths(value) if q.is_file()}
    for key in outputs:
        for out in _paths(getattr(args, key, None)):
            if out.resolve() in inputs:
                raise InputError(f"--{key} {out} is also the command's input (--{inputs[out.resolve()]}); "
                                 "choose another path")
            if command not in FOLDER_OUTPUTS and out.is_dir():
                raise InputError(f"--{key} {out} is a folder; give the file to write")
            if command in MODEL_OUTPUTS and out.suffix.lower() == ".json":
                raise InputError(f"--{key} {out}: the model's card is written beside it as NAME.json; "
                                 "give the model another suffix (.safetensors, .skops)")


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    command = args.command + (f" {args.gesture_command}" if getattr(args, "gesture_command", None) else "")
    name = f"dronelight {args.command}"
    try:
        check_arguments(command, args)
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
