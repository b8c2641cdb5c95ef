"""One session on one machine: the launcher of ``insetnav up``, its child processes and router,
the operator commands, patrols, the in-process lockstep runner and ``insetnav plan``.
"""
