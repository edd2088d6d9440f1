"""``python -m biped_sim.cli``: kept so that the invocation of earlier releases still works; the
same as the ``biped-walk`` console script (:mod:`biped_sim.app.cli.main`, a composition root)."""
from biped_sim.app.cli.main import entry

if __name__ == "__main__":
    entry()
