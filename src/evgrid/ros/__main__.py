"""``python -m evgrid.ros``: the same as the ``evgrid-ros`` console script."""

import sys

from evgrid.ros import main

sys.exit(main())
