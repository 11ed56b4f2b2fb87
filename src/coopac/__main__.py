import sys

from coopac.cli import main

sys.exit(main())
