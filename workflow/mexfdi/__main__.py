import sys

from mexfdi import jobenv

# Before anything loads numpy, OpenBLAS or numba: they read their settings when they load.
jobenv.apply()

from mexfdi.cli import main  # noqa: E402

sys.exit(main())
