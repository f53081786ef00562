import sys

from mavguide.cli import main

sys.exit(main())
