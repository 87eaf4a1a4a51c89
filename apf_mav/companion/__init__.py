"""The companion daemon: config, the fixed-rate loop, the engagement state machine and its
failsafes, fleet and status over Zenoh, and the ``run``, ``config check`` and ``demo``
commands. See ``docs/companion.md``."""
