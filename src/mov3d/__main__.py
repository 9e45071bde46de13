import sys

from mov3d.cli import main

sys.exit(main())
