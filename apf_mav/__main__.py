import sys

from apf_mav.cli import main

sys.exit(main())
