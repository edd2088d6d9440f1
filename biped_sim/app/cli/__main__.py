"""``python -m biped_sim.app.cli``: the same as the ``biped-walk`` console script."""
from biped_sim.app.cli.main import entry

entry()
