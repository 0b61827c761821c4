"""The shared CLI runner: exit codes of typer.Exit, user errors and OS errors."""

from __future__ import annotations

import pytest
import typer

from psychodrive._cli import run_app
from psychodrive.errors import InputError

app = typer.Typer()


@app.command()
def leave(code: int) -> None:
    raise typer.Exit(code)


@app.command()
def bad() -> None:
    raise InputError("data.csv, row 3, column 'rating': 9 is outside the scale 1..5")


@app.command()
def oserr() -> None:
    open("/nonexistent-dir/x.csv", "w")  # noqa: SIM115


@app.command()
def ok() -> None:
    typer.echo("fine")


@pytest.mark.parametrize("code", [1, 2, 7])
def test_typer_exit_codes_survive(code):
    with pytest.raises(SystemExit) as e:
        run_app(app, ["leave", str(code)])
    assert e.value.code == code


def test_success_returns_normally(capsys):
    run_app(app, ["ok"])
    assert capsys.readouterr().out == "fine\n"


def test_user_error_is_one_line_and_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        run_app(app, ["bad"])
    assert e.value.code == 2
    assert "error: data.csv, row 3, column 'rating'" in capsys.readouterr().err


def test_os_error_names_the_path(capsys):
    with pytest.raises(SystemExit) as e:
        run_app(app, ["oserr"])
    assert e.value.code == 2
    assert "/nonexistent-dir/x.csv" in capsys.readouterr().err


def test_usage_error_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        run_app(app, ["leave", "notanumber"])
    assert e.value.code == 2


def _run_ok(main, argv):
    """Run a CLI main; success is a normal return or a SystemExit with status 0."""
    try:
        main(argv)
    except SystemExit as e:
        assert e.code in (0, None)


@pytest.mark.parametrize(
    ("module", "argv", "shown"),
    [
        ("driveoff_sim.cli", ["upshift", "--help"], "[m/s^2]"),
        ("driveoff_sim.cli", ["clutch-life", "--help"], "Annual mileage [km]"),
        ("psychodrive.cli", ["analyze", "--help"], "reports/<study name>/"),
    ],
)
def test_help_texts_are_shown_verbatim(module, argv, shown, capsys):
    """Units in brackets and <placeholders> are text, not markup to be swallowed."""
    import importlib

    _run_ok(importlib.import_module(module).main, argv)
    out = " ".join(capsys.readouterr().out.split())
    assert shown in out


@pytest.mark.parametrize("module", ["driveoff_sim.cli", "psychodrive.cli"])
def test_version_option(module, capsys):
    import importlib

    _run_ok(importlib.import_module(module).main, ["--version"])
    assert capsys.readouterr().out.strip().endswith("0.1.0")


@pytest.mark.parametrize("module", ["driveoff_sim.cli", "psychodrive.cli"])
def test_command_list_shows_whole_sentences(module, capsys, monkeypatch):
    """`driveoff-sim --help` listed "cooling  Oil-flow cooling study (Fig." and
    `psychodrive --help` "plan  Monte-Carlo power of the study's analysis vs." (click cut
    the docstring at the first period): every command has a short help that is shown whole,
    and the usage names the arguments as the README does (STUDY_DIR, not study_dir)."""
    import importlib
    import re

    monkeypatch.setenv("COLUMNS", "100")
    mod = importlib.import_module(module)
    _run_ok(mod.main, ["--help"])
    out = capsys.readouterr().out
    listing = out[out.index("Commands") :].splitlines()[1:]
    rows = [ln.strip() for ln in listing if ln.strip()]
    names = [c.name for c in typer_commands(mod.app)]
    text = " ".join(rows)
    for name in names:
        assert re.search(rf"(^| ){re.escape(name)} ", text), name
    assert "..." not in text
    for entry in re.split(r"(?<=\.) (?=[a-z-]+ )", text):
        assert entry.endswith("."), entry
    for name in names:
        _run_ok(mod.main, [name, "--help"])
        usage = capsys.readouterr().out.split("\n", 3)[:3]
        assert not re.search(r"\{[a-z_]+\}", " ".join(usage)), (name, usage)


def typer_commands(app):
    """The registered commands of a typer app with their CLI names."""
    import types

    out = []
    for c in app.registered_commands:
        name = c.name or c.callback.__name__.replace("_", "-")
        out.append(types.SimpleNamespace(name=name))
    return out


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["driveoff", "--out", ""], "--out ''"),
        (["cycle", ""], "argument 2 ''"),
        (["cycle", "urban", "--vehicle="], "--vehicle="),
    ],
)
def test_an_empty_argument_is_named_not_taken_for_the_current_folder(
    tmp_path, capsys, monkeypatch, argv, named
):
    """``--out ''`` had written into the current folder (exit 0); ``cycle ''`` said only
    "No such file or directory" (options review)."""
    from driveoff_sim.cli import main

    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert f"{named}: expected a value, got an empty string" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
