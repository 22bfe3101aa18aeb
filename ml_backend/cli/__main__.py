"""``python -m ml_backend.cli``: the ``facepersona`` command line."""

from . import main

raise SystemExit(main())
