"""What a run leaves behind and how it is seen: the MCAP recorder, Foxglove scenes (recorded
and live), the report and its figures.
"""
