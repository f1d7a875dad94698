"""The command-line tools: hfv-sim, hfv-score, hfv-replay, hfv-montecarlo, hfv-demo,
hfv-analyze and hfv-param (setup.py's ``console_scripts``); ``docs`` and ``warm`` are run
with ``python -m``."""
