import sys

from granjax.cli import main

sys.exit(main())
