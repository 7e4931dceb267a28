"""Statistics on the public output tables: the paper's physics tables, peak fits,
per-figure statistics and the comparison report.

Statistics read tables (rbcvision/contracts.py columns), never a stage's internals.
"""
