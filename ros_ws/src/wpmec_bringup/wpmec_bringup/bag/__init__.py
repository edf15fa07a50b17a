"""Recorded runs: what a bag of a wpmec run holds, replaying it, comparing runs.

- ``run_data.py``  the slot of each recorded message, ``RunData`` (scenario, states, decisions,
                   metrics of a run) and ``info_dict``
- ``player.py``    ``Player``: publishes a bag with its timing and QoS (``wpmec bag play``)
- ``compare.py``   per-slot comparison of two runs, CSV export, the what-if replay
The command line is ``cli/bag.py``; the file format (rosbag2 MCAP) is ``wpmec_sim.bag``.
"""
from .compare import SlotComparison, compare_runs, export_csv, resimulate, whatif
from .player import PlayError, PlayOptions, Player, PlayStats, play_bag
from .run_data import RunData, info_dict, load_run, scenario_of

__all__ = ["RunData", "load_run", "scenario_of", "info_dict", "PlayOptions",
           "PlayStats", "PlayError", "Player", "play_bag", "compare_runs", "SlotComparison",
           "resimulate", "export_csv", "whatif"]
