"""The notebooks run as tests (nbmake) in kernels whose working directory is notebooks/.

A relative ``PYTHONPATH`` (a development checkout's ``PYTHONPATH=src``) would resolve there to
nothing, and the kernels would import whichever ``constrained_control`` is installed instead of
the sources under test: make its entries absolute, relative to where pytest was started.
"""

import os

_entries = os.environ.get("PYTHONPATH", "")
if _entries:
    os.environ["PYTHONPATH"] = os.pathsep.join(
        os.path.abspath(e) if e else e for e in _entries.split(os.pathsep)
    )
