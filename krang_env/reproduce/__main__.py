"""``python -m krang_env.reproduce --out DIR``."""

from krang_env.reproduce import main

raise SystemExit(main())
