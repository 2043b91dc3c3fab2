"""`python -m tasknet ...` = the `tasknet` command."""

from tasknet.deploy.__main__ import entry

entry()
