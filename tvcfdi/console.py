"""The console entry points' common behaviour: one-line warnings and Ctrl-C."""
from __future__ import annotations

import functools
import sys
import warnings

EXIT_INTERRUPTED = 130


def entry_point(prog):
    """Decorate a console ``main(argv)``: a warning prints as one line
    ``<prog>: warning: ...`` and Ctrl-C as ``<prog>: interrupted`` with exit
    status :data:`EXIT_INTERRUPTED`, never as a traceback."""
    def decorate(main):
        @functools.wraps(main)
        def run(argv=None):
            with warnings.catch_warnings():
                warnings.showwarning = lambda message, *_a, **_k: print(f"{prog}: warning: {message}",
                                                                       file=sys.stderr)
                try:
                    return main(argv)
                except KeyboardInterrupt:
                    print(f"{prog}: interrupted", file=sys.stderr)
                    return EXIT_INTERRUPTED
        return run
    return decorate
