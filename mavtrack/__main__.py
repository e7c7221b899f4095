import sys

from mavtrack.cli import main

sys.exit(main())
