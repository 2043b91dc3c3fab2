import sys

from tasknet.deploy.cli import main

sys.exit(main())
