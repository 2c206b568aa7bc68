import sys

from mmintent.cli import main

sys.exit(main())
