"""`python -m tasknet.deploy ...`: how the launcher starts every role, and the `tasknet` command."""

import sys

from tasknet import native

native.install()   # the compiled hot path, while fresh, before any hot module is imported

from tasknet.deploy.cli import main  # noqa: E402

sys.exit(main())
