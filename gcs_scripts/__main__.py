"""`python -m gcs_scripts`: the `aftc` command line."""
import sys

from gcs_scripts.cli.main import main

sys.exit(main())
