"""Import meshcat once, quietly.

meshcat 0.3 imports its zmq server module at import time, which triggers
pyzmq's "zmq.eventloop.ioloop is deprecated" DeprecationWarning; nothing in
kdgc uses that event loop, so the warning is silenced here.
"""

import warnings

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="zmq.eventloop.ioloop is deprecated",
                            category=DeprecationWarning)
    import meshcat  # noqa: F401
    import meshcat.animation  # noqa: F401
    import meshcat.geometry  # noqa: F401
