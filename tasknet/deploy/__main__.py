"""`python -m tasknet.deploy ...` and the `tasknet` command: how the launcher starts every role, and the CLI."""

import sys

from tasknet.deploy.cli import interrupt


def entry() -> None:
    """The compiled hot path, while fresh, before any hot module is imported; then the command.  A Ctrl-C while
    Python still imports is one line and exit 130, as it is later (deploy/cli/commands.main)."""
    interrupt.arm()
    try:
        from tasknet import native

        native.install()
        from tasknet.deploy.cli.commands import main
    except (KeyboardInterrupt, ImportError) as exc:
        sys.exit(interrupt.refuse_unless_interrupt(exc))
    sys.exit(main())


if __name__ == "__main__":
    entry()
