"""flexdesign: calibrated flexible-link plant, adaptive controller, closed loop and simulation.

The reference case is the adaptive trajectory controller with adaptive friction compensation of
Erfanian & Kabganian (2009).  Start with :func:`flexdesign.params.load_params`,
:func:`flexdesign.simulate.simulate` and the ``flexdesign`` command line.
"""

__all__ = ["__version__"]
__version__ = "0.1.0"
