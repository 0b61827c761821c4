"""Helpers shared by the ``psychodrive`` and ``driveoff-sim`` command lines."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable

import typer
from rich.console import Console
from rich.markup import escape

from psychodrive.errors import PsychodriveError

try:  # typer >= 0.23 vendors click as typer._click
    from typer._click.exceptions import ClickException
except ImportError:  # pragma: no cover - older typer on top of click
    from click import ClickException

__all__ = ["make_app", "version_callback", "run_app"]

_err_console = Console(stderr=True)


def version_callback(program: str, version: str) -> Callable[[bool], None]:
    """An eager ``--version`` option callback printing ``<program> <version>``."""

    def _callback(value: bool) -> None:
        if value:
            typer.echo(f"{program} {version}")
            raise typer.Exit()

    return _callback


def make_app(name: str, version: str, help: str, root_doc: str) -> typer.Typer:
    """A typer app with the project's settings and an eager ``--version`` option.

    Parameters
    ----------
    name : str
        Program name (``psychodrive``, ``driveoff-sim``).
    version : str
        Version printed by ``--version``.
    help : str
        Help text of the app.
    root_doc : str
        Docstring of the root callback (shown by ``--help``).
    """
    app = typer.Typer(
        name=name,
        help=help,
        no_args_is_help=True,
        add_completion=False,
        pretty_exceptions_enable=False,
        # help texts carry units in brackets ([m/s^2], [%]): not rich markup
        rich_markup_mode=None,
    )

    # the option object is built here (not in an annotation): with postponed
    # annotations typer evaluates annotation strings in module globals
    version_option = typer.Option(
        False, "--version", callback=version_callback(name, version), is_eager=True
    )

    def _root(version_: bool = version_option) -> None:
        pass

    _root.__doc__ = root_doc
    app.callback()(_root)
    return app


#: The arguments of the command line being run (for checks click cannot make: which
#: option an extra value followed).
LAST_ARGV: list[str] | None = None


def run_app(app: typer.Typer, argv: list[str] | None = None) -> None:
    """Run a typer app, turning user errors into a one-line message and exit status 2.

    :class:`~psychodrive.errors.PsychodriveError` → ``error: <message>`` on stderr,
    exit 2; an OS error (unwritable or misnamed output path) → its
    file and reason, exit 2; click usage errors → click's message and its exit code; Ctrl-C → exit 130;
    ``kill PID`` of the console script → worker processes terminated, then death by SIGTERM.
    """
    global LAST_ARGV
    LAST_ARGV = list(sys.argv[1:] if argv is None else argv)
    # only the console script (argv None) takes over SIGTERM: an application calling
    # main([...]) keeps its own handling of the signal
    installed = _on_sigterm() if argv is None else False
    try:
        return _run(app, argv)
    except _Terminated:
        _err_console.print("terminated")
    finally:
        LAST_ARGV = None  # never stale for a later in-process call (CliRunner)
        if installed:
            import signal

            signal.signal(signal.SIGTERM, signal.SIG_DFL)
    # the clean-up ran: die of the signal, so the parent sees a SIGTERM death (shell: 143)
    import os
    import signal

    os.kill(os.getpid(), signal.SIGTERM)


class _Terminated(BaseException):
    """SIGTERM arrived (``kill PID``): unwind like Ctrl-C, so staged outputs are removed."""


def _on_sigterm():
    """Make ``kill PID`` stop the command cleanly: its worker processes are terminated (a
    plain kill of ``psychodrive pipeline`` left two workers asleep under init) and the
    command unwinds through its ``finally`` blocks (staging folders are removed).

    Returns whether the handler was installed (not in a thread other than the main one).
    """
    import os
    import signal

    owner = os.getpid()

    def handler(signum, frame):
        if os.getpid() != owner:  # a forked worker: die as before
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGTERM)
            return
        import multiprocessing

        for child in multiprocessing.active_children():
            child.terminate()
        raise _Terminated

    try:
        signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        return False
    return True


def _empty_argument(args: list[str]) -> str | None:
    """What names an empty argument (``--out ''`` had meant the current folder, ``cycle ''``
    said "No such file or directory" without the argument; options review), or ``None``."""
    for i, a in enumerate(args):
        if a == "":
            prev = args[i - 1] if i else ""
            return f"{prev} ''" if prev.startswith("-") else f"argument {i + 1} ''"
        if a.startswith("--") and a.endswith("="):
            return a
    return None


def _run(app: typer.Typer, argv: list[str] | None) -> None:
    try:
        empty = _empty_argument(list(sys.argv[1:] if argv is None else argv))
        if empty is not None:
            raise PsychodriveError(f"{empty}: expected a value, got an empty string")
        code = app(args=argv, standalone_mode=False)
        if isinstance(code, int) and code != 0:  # typer.Exit(n) is returned, not raised
            sys.exit(code)
    except PsychodriveError as exc:
        _err_console.print(
            f"[bold red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True
        )
        sys.exit(2)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except OSError as exc:  # e.g. --out names a folder where a file is expected
        where = f"{exc.filename}: " if exc.filename else ""
        msg = f"{where}{exc.strerror or exc}"
        _err_console.print(f"[bold red]error:[/] {escape(msg)}", highlight=False, soft_wrap=True)
        sys.exit(2)
    except MemoryError as exc:
        # plan --subjects 10000 --sims 100000 under a memory limit ended in a numpy
        # traceback (review)
        detail = f" ({exc})" if str(exc) else ""
        text = (
            f"out of memory{detail}: ask for less at once (fewer subjects, simulations, APPs "
            "or a shorter cycle)"
        )
        try:
            _err_console.print(
                f"[bold red]error:[/] {escape(text)}", highlight=False, soft_wrap=True
            )
        except Exception:  # noqa: BLE001 - out of memory while printing (rich imports)
            # memory ran out while modules loaded and the console's own imports failed
            # too: a nested traceback (README review); the plain bytes need no memory
            os.write(2, f"error: {text}\n".encode("utf-8", "replace"))
        sys.exit(1)
    except (typer.Abort, KeyboardInterrupt):
        _err_console.print("aborted")
        sys.exit(1)
    except ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
