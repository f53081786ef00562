import sys

from mavguide.cli.main import main

sys.exit(main())
