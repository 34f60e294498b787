"""``python -m krang_env.studies.reproduce --out DIR``."""

from krang_env.studies.reproduce import main

raise SystemExit(main())
