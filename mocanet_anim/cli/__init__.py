"""The ``mocanet-anim`` command line.

One module per verb (``mocanet_anim/cli/<verb>.py``), loaded lazily, so ``mocanet-anim rigs`` never
imports torch or mediapipe. Command bodies parse options and call the library; shared options are
in :mod:`mocanet_anim.cli._options`, the output conventions in :mod:`mocanet_anim.cli._output`:
results ("Wrote ...", summaries, ``--json`` objects) on stdout; progress, warnings and errors on
stderr.

Exit codes: 0 success; 1 a problem with the input (a one-line message on stderr); 2 misuse of the
command line (click's usage errors); 123 an internal error (a bug: the traceback is shown with
``--verbose``); 130, 143 and 129 after SIGINT (Ctrl-C), SIGTERM and SIGHUP: the run stops, its
staged files are removed and every existing file is left as it was (128 + the signal's number).
"""

from __future__ import annotations

import contextlib
import importlib
import os
import signal
import sys
import threading
import traceback
from collections.abc import Iterator
from typing import Any

import click

from mocanet_anim._fsutil import Interrupted, note_stop, raise_if_stopped
from mocanet_anim._version import __version__
from mocanet_anim.errors import MocanetError

EXIT_INPUT = 1
EXIT_INTERNAL = 123

#: command name -> "module:attribute" of a click command, imported on first use.
LAZY_COMMANDS: dict[str, str] = {
    "rigs": "mocanet_anim.cli.rigs:rigs_command",
    "convert": "mocanet_anim.cli.convert:convert_command",
    "inspect": "mocanet_anim.cli.inspect:inspect_command",
    "extract": "mocanet_anim.cli.extract:extract_command",
    "export": "mocanet_anim.cli.export:export_command",
    "train": "mocanet_anim.cli.train:train_command",
    "rig": "mocanet_anim.cli.rig:rig_group",
    "addon": "mocanet_anim.cli.addon:addon_group",
    "evaluate": "mocanet_anim.cli.evaluate:evaluate_command",
    "retarget": "mocanet_anim.cli.retarget:retarget_command",
    "canonicalize": "mocanet_anim.cli.canonicalize:canonicalize_command",
}


_STOP_WORDS = {signal.SIGINT: "Interrupted.", signal.SIGTERM: "Terminated.", signal.SIGHUP: "Hung up."}


_HANDLED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _raise_interrupted(signum: int, _frame: object) -> None:
    # the first signal stops the run; later ones must not cut its cleanup short. It is also
    # recorded, in case Python drops the exception (a handler run inside a __del__ method)
    for s in _HANDLED:
        signal.signal(s, signal.SIG_IGN)
    note_stop(signum)
    raise Interrupted(signum)


def _exit_now(signum: int, _frame: object) -> None:
    # before a command runs (and after it), nothing is being written: stop at once
    os._exit(128 + int(signum))


if threading.current_thread() is threading.main_thread() and os.path.basename(sys.argv[0]) == "mocanet-anim":
    # the console script: a signal during start-up ends it with 128 + the signal's number, not a traceback
    for _s in _HANDLED:
        with contextlib.suppress(ValueError, OSError):
            signal.signal(_s, _exit_now)


@contextlib.contextmanager
def _signals_as_interrupts() -> Iterator[None]:
    """SIGINT, SIGTERM and SIGHUP raise :class:`Interrupted` in the main thread while a command runs."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {}
    note_stop(None)
    for s in _HANDLED:
        with contextlib.suppress(ValueError, OSError):
            old[s] = signal.signal(s, _raise_interrupted)
    try:
        yield
    except BaseException as exc:
        if not isinstance(exc, KeyboardInterrupt):
            raise_if_stopped()  # once asked to stop, a later failure is not what the run ends with
        raise
    else:
        raise_if_stopped()  # a signal whose exception was dropped still ends the command with its status
    finally:
        for s, h in old.items():
            if h is not None:
                signal.signal(s, h)


class InputProblem(click.ClickException):
    """A :class:`MocanetError` on its way out: ``Error: <message>`` on stderr, exit status 1."""

    exit_code = EXIT_INPUT


class LazyGroup(click.Group):
    """A click group whose subcommands are imported only when they are run or listed.

    It is also where errors cross into the command line: a :class:`MocanetError` becomes a
    one-line message and exit status 1; any other exception is a bug, reported in one line with
    exit status 123 (full traceback with ``--verbose``).
    """

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(set(super().list_commands(ctx)) | set(LAZY_COMMANDS))

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in LAZY_COMMANDS:
            module_name, attr = LAZY_COMMANDS[cmd_name].split(":")
            try:
                module = importlib.import_module(module_name)
            except ModuleNotFoundError as exc:
                if exc.name and module_name.startswith(exc.name):
                    return None  # this command is not part of this installation
                raise
            command: click.Command = getattr(module, attr)
            return command
        return super().get_command(ctx, cmd_name)

    def invoke(self, ctx: click.Context) -> Any:
        verbose = "--verbose" in sys.argv or bool(ctx.params.get("verbose"))
        try:
            with _signals_as_interrupts():
                return super().invoke(ctx)
        except (click.exceptions.Exit, click.ClickException, click.exceptions.Abort):
            raise
        except MocanetError as exc:
            if verbose:
                traceback.print_exc()
            raise InputProblem(str(exc).splitlines()[0] if str(exc) else type(exc).__name__) from None
        except KeyboardInterrupt as exc:
            signum = getattr(exc, "signum", signal.SIGINT)
            click.echo(_STOP_WORDS.get(signum, "Interrupted."), err=True)
            raise click.exceptions.Exit(128 + int(signum)) from None
        except Exception as exc:  # noqa: BLE001 - the last line of defence
            if verbose:
                traceback.print_exc()
            msg = str(exc).splitlines()[0] if str(exc) else ""
            click.echo(
                f"Internal error: {type(exc).__name__}: {msg} (a bug; rerun with --verbose and report it)",
                err=True,
            )
            raise click.exceptions.Exit(EXIT_INTERNAL) from None


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="mocanet-anim")
@click.option("--verbose", is_flag=True, help="Show full tracebacks on errors.")
@click.pass_context
def cli(ctx: click.Context, verbose: bool) -> None:
    """Turn a video of a person into a 3D animation on a named rig (BVH, glTF/GLB, USD)."""
    ctx.ensure_object(dict)
    ctx.obj["verbose"] = verbose


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point.

    As the ``mocanet-anim`` command, the process ends as soon as the command has finished and its
    files are committed: other threads are waited for, the exit handlers run (temporary folders,
    worker processes), the output streams are flushed, and the interpreter's teardown (freeing
    every module and object: 0.1-0.2 s after an export) is skipped. Elsewhere (``python -m``, an
    embedding program) it returns or raises ``SystemExit`` as usual.
    """
    try:
        cli.main(args=argv, prog_name="mocanet-anim")
    except SystemExit as exc:
        if argv is not None or os.path.basename(sys.argv[0]) != "mocanet-anim":
            raise
        _exit_now_cleanly(exc.code)
        raise


def _exit_now_cleanly(code: object) -> None:
    """:func:`os._exit` with ``code`` (``SystemExit``'s meaning) after what a normal exit does for the program."""
    import atexit  # noqa: PLC0415

    if threading.current_thread() is not threading.main_thread():
        return
    if code is None:
        status = 0
    elif isinstance(code, int):
        status = code
    else:
        with contextlib.suppress(Exception):
            print(code, file=sys.stderr)
        status = 1
    for t in threading.enumerate():
        if t is not threading.current_thread() and not t.daemon:
            t.join()
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(status & 0xFF)
