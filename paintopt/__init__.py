"""paintopt: from a scan of an unknown part to a validated UR5 spray-painting trajectory.

Pipeline (one subpackage per stage): ``problem`` -> ``robot`` -> ``scan`` -> ``coverage`` ->
``collision`` + ``ik`` -> ``timing`` -> ``validate`` -> ``paint`` -> ``export``; ``viz`` is the
only place that imports meshcat.
"""

import logging

__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())
