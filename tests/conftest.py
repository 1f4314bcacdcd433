"""What the whole suite needs of the process that runs it."""

import signal

# A suite started with SIGINT ignored (a background job of a non-interactive shell, nohup) hands that on
# to every process it starts, and Python then neither raises KeyboardInterrupt nor installs its handler:
# the Ctrl-C tests would see a spectralc that cannot be interrupted, as it rightly is under nohup. They
# test spectralc as a terminal runs it, so the suite restores Python's own handling (its children,
# after exec, then start with the default disposition).
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
