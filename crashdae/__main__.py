"""``python -m crashdae``: the command line (the same as the ``crashdae`` script)."""
from crashdae.app.cli import run

run()
