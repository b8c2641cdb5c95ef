"""Judging a run on ground truth (pure): the invariant-set contract monitor, who was at fault
in a contact, the run metrics and the end-to-end scan deadlines.
"""
