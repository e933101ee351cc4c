"""Bad input tried in bulk: seeded fuzz targets over every parser of the toolkit, and the engine that runs them.

A target turns a seeded random stream into inputs for one parser (a wire-protocol codec, a device
emulator's request handler, a driver's receive path, a file loader, a command line) and judges each
outcome against the parser's contract: the documented error, or a value that passes the target's
checks. Anything else (another exception, a hang, a wrong value) is a failure with a reproducible
example. ``tools/fuzz.py`` runs the targets from the command line; ``tests/fuzz`` runs them at CI size.
"""
