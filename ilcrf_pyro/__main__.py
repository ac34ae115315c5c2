"""``python -m ilcrf_pyro`` is the ``ilcrf`` command."""

import sys

from ilcrf_pyro.cli import main

sys.exit(main())
