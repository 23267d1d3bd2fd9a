import sys

from simradar.cli.main import main

sys.exit(main())
