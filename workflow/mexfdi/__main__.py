import sys

from mexfdi.cli import main

sys.exit(main())
