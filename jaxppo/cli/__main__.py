"""`python -m jaxppo.cli ...`: the `jaxppo` command."""

import sys

from jaxppo.cli import main

sys.exit(main())
