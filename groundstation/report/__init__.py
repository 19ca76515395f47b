"""``mpcgps report``: one self-contained HTML page of an evaluation, a training run or the table.

sources.py reads a folder into records, figures.py draws them with plotly, page.py writes the
page, cli.py is the command.
"""
