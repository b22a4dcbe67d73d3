"""The command line's help and console helpers: one screen per command (24 lines at 80 columns), and the rest on request.

``piezo-uio COMMAND --help`` lists the common options; ``--help-all`` every option. An option of the long
help only is added with ``help=more("...")``: it is parsed the same way, only left out of the short help.
Old spellings of an option (``--sine-y`` for ``--quasistatic-y``, ``--out`` and ``--report`` for
``--out-dir``) are aliases: they work, the help shows the current name only (:data:`ALIASES`).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys

__all__ = ["ALIASES", "Formatter", "more", "add_help_options", "finish_help", "LevelFormatter", "warnings_only",
           "folder_mb"]

#: old spellings that still work, hidden from the help: {alias: the option's name}
ALIASES = {"--sine-y": "--quasistatic-y", "--sine-z": "--quasistatic-z", "--out": "--out-dir",
           "--report": "--out-dir"}

_MORE = "\0more\0"  # marks the help of an option shown by --help-all only
_FULL = {"on": False}  # (set while the long help is formatted)


def more(text: str) -> str:
    """The help text of an option that only ``--help-all`` shows."""
    return _MORE + text


class Formatter(argparse.HelpFormatter):
    """Short option lists: ``-o, --output OUT`` (the metavar once), aliases hidden, and the options of
    :func:`more` left out of the short help (and of its usage line)."""

    def __init__(self, prog, indent_increment=2, max_help_position=24, width=None):
        super().__init__(prog, indent_increment, max_help_position, width)

    def _format_action_invocation(self, action):
        if not action.option_strings:
            return super()._format_action_invocation(action)
        names = [s for s in action.option_strings if s not in ALIASES]
        if action.nargs == 0:
            return ", ".join(names)
        return ", ".join(names) + " " + self._format_args(action, self._get_default_metavar_for_optional(action))

    def add_usage(self, usage, actions, groups, prefix=None):
        super().add_usage(usage, [a for a in actions if _shown(a)], groups, prefix)

    def add_argument(self, action):
        if _shown(action):
            if isinstance(action.help, str) and action.help.startswith(_MORE):
                action = _copy_with_help(action, action.help[len(_MORE):])
            super().add_argument(action)


def _shown(action) -> bool:
    h = action.help
    if h == argparse.SUPPRESS:
        return False
    return _FULL["on"] or not (isinstance(h, str) and h.startswith(_MORE))


def _copy_with_help(action, text):
    import copy

    a = copy.copy(action)
    a.help = text
    return a


class _HelpAll(argparse.Action):
    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        _FULL["on"] = True
        try:
            parser.print_help()
        finally:
            _FULL["on"] = False
        parser.exit()


def add_help_options(q: argparse.ArgumentParser) -> None:
    """``-h, --help``; :func:`finish_help` adds ``--help-all`` once the command's options are known."""
    q.add_argument("-h", "--help", action="help", help="this help")


def finish_help(q: argparse.ArgumentParser) -> None:
    """``--help-all`` for a command with options of the long help only (and ``-h`` says so)."""
    if any(isinstance(a.help, str) and a.help.startswith(_MORE) for a in q._actions):
        for a in q._actions:
            if "--help" in a.option_strings:
                a.help = "this help; --help-all: every option"
        q.add_argument("--help-all", action=_HelpAll, help=more("every option (default: off)"))


class LevelFormatter(logging.Formatter):
    """``piezo-uio: warning: ...`` for a logged warning, ``piezo-uio: ...`` for a note (-v)."""

    def format(self, record: logging.LogRecord) -> str:
        level = "" if record.levelno < logging.WARNING else f"{record.levelname.lower()}: "
        return f"piezo-uio: {level}{record.getMessage()}"


def warnings_only(msg: str) -> None:
    """The echo of ``-q``: of a block of status lines only its warnings, on stderr."""
    for line in str(msg).splitlines():
        text = line.strip()
        if text.lower().startswith("warning:"):
            print(f"piezo-uio: warning: {text[8:].strip()}", file=sys.stderr, flush=True)


def folder_mb(path: str) -> float:
    """The size of the files in ``path`` [MB]."""
    return sum(e.stat().st_size for e in os.scandir(path) if e.is_file()) / 1e6 if os.path.isdir(path) else 0.0
