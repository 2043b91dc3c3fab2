"""The Python API's argument checks: each argument's type here, one line naming it (ClusterError), and then
`tasknet up`'s own checks of the whole command line in its words (cli/cli_up.plan_up), before anything starts."""

from __future__ import annotations

import math
from pathlib import Path


class ClusterError(RuntimeError):
    """The cluster could not start, or did not get where it was asked to within its timeout."""


def check_bool(name: str, value: object) -> None:
    if not isinstance(value, bool):
        raise ClusterError(f"{name}: must be True or False, got {value!r}")


def check_choice(name: str, value: object, choices: tuple[str, ...]) -> None:
    if value not in choices or not isinstance(value, str):
        raise ClusterError(f"{name}: must be one of {', '.join(choices)}, got {value!r}")


def check_int(name: str, value: object, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ClusterError(f"{name}: must be an integer >= {low}, got {value!r}")


def check_number(name: str, value: object) -> None:
    """A finite positive number (the range itself is `tasknet up`'s to check, in its words)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ClusterError(f"{name}: must be a finite number > 0, got {value!r}")


def check_path(name: str, value: object) -> None:
    if not isinstance(value, (str, Path)) or not str(value).strip():
        raise ClusterError(f"{name}: must be a path (or a name), not {value!r}")


def checked_as_up(argv: list[str]) -> int:
    """`tasknet up`'s own checks of these arguments (cli/cli_up.plan_up), in its words; nothing started or written.
    Returns the scenario's horizon."""
    from tasknet.bus.records import RecordsError
    from tasknet.bus.security import CredentialsError
    from tasknet.deploy.cli.cli_args import CliError
    from tasknet.deploy.cli.cli_up import plan_up
    from tasknet.deploy.cli.commands import build_parser
    from tasknet.deploy.results.files import FileError, is_system_folder
    from tasknet.model.system import ScenarioError

    try:
        args = build_parser().parse_args(["up", *argv])
        if is_system_folder(Path(args.out)):
            raise CliError(f"out: {args.out} is a system folder; write runs to a folder of your own")
        return int(plan_up(args).sc.horizon)
    except (CliError, ScenarioError, FileError, RecordsError, CredentialsError) as exc:
        raise ClusterError(str(exc)) from None
