"""``insetnav bench NAME``: one module per benchmark (dispatched by
:mod:`deploy.bench.command`) and the helpers they share (:mod:`deploy.bench.common`).
"""
