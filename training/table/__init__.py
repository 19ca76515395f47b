"""``mpcgps table``: the paper's Table 1 (§V-D), every cell trained, exported and flown.

A cell is one task (cylinder → forest, hallway → winding hallway), one model error, one
variant and one training seed (grid.py). Running a cell (cell.py) is a paper-size training
run, its export and its test flights over MAVLink, each step resumable from what the cell's
folder holds. Cells run one after another on this machine or as Ray tasks on a cluster
(backends.py); the report (report.py) puts our figures beside the paper's.
"""
