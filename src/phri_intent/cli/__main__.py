"""``python -m phri_intent.cli``: the ``phri-intent`` command."""

from phri_intent.cli import main

raise SystemExit(main())
