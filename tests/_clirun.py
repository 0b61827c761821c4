"""Run the ``psychodrive`` command line in-process and return its exit status."""

from __future__ import annotations


def run_cli(argv: list[str]) -> int:
    """Exit status of ``psychodrive ARGV`` (``main()`` may return or raise SystemExit)."""
    from psychodrive.cli import main

    try:
        main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


def run_sim(argv: list[str]) -> int:
    """Exit status of ``driveoff-sim ARGV``."""
    from driveoff_sim.cli import main

    try:
        main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0
