import sys

from mtjsim.cli import main

sys.exit(main())
