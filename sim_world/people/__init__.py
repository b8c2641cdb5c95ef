"""People in the simulated world: scripted walkers, the social force crowd, teleoperated humans
(``insetnav human``) and people joining and leaving a running session.
"""
