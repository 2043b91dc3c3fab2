"""`python -m tasknet ...` = the `tasknet` command."""

from tasknet.deploy.cli import entry

entry()
