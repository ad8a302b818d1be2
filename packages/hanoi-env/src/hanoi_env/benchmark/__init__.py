"""hanoi-bench: the paper's evaluation protocol and tables for any installed agent.

``hanoi-bench run --agent NAME --setting all`` plays 50 fixed episodes per setting and
streams one JSON line per episode; ``hanoi-bench report`` turns results files into the
paper's Table II (and Table I from energy-meter files); ``hanoi-bench plans`` grades text
plans (Tables III and IV) and ``hanoi-bench plan-queries`` renders the image pairs VLM
planners are asked about. See ``hanoi-bench --help``.

Rooms, one job each:

- :mod:`~hanoi_env.benchmark.agents`: the agent protocol, entry-point discovery
  (``hanoi_env.agents``), the ``scripted`` (privileged) and ``random`` agents;
- :mod:`~hanoi_env.benchmark.settings`, :mod:`~hanoi_env.benchmark.protocols`,
  :mod:`~hanoi_env.benchmark.init_states`: what is played (``move`` ... ``hanoi7``, the
  robustness settings, their fixed seeded episodes) and under which rules (``paper``,
  ``strict``);
- :mod:`~hanoi_env.benchmark.results`: the JSONL results format (schema there), resume;
- ``run/``: playing episodes. ``episode`` (the loop, with hooks for video and energy),
  ``rows`` (the results row), ``runner`` (the env an agent gets; one worker's agent),
  ``session`` (one run, from options to a results file), ``parallel`` (this process,
  ``--workers`` processes, ``--ray``), ``energy`` (energy-meter, optional), ``video``,
  ``provenance``, ``locking``, ``interrupts``;
- ``report/``: results files into tables. ``load`` (files into groups), ``aggregate``
  (a group's figures), ``table2``, ``training`` (Table I), ``summary`` (``summary.json``),
  ``robustness``, ``supervision``, ``plots``, ``paper`` (the paper's figures), ``stats``,
  ``tables`` (Markdown, LaTeX, CSV), ``write`` (``hanoi-bench report``);
- ``plans/``: planning quality (Tables III and IV). ``grading`` (plans classified by
  simulation), ``parse``, ``pddl`` (PDDL plans into commands), ``queries`` (image pairs
  for VLM planners);
- :mod:`~hanoi_env.benchmark.workflows`: ``demo`` and ``reproduce``;
- :mod:`~hanoi_env.benchmark.cli`: the ``hanoi-bench`` command; ``errors``: its typed errors.

Python use::

    from hanoi_env.benchmark.run.energy import open_energy
    from hanoi_env.benchmark.run.session import RunOptions, run_benchmark
    from hanoi_env.benchmark.report import write_report

    with open_energy() as energy:
        energy.measure_idle(10)
        summary = run_benchmark(RunOptions(agent="nsm", setting="hanoi3", episodes=50, protocol="paper"), energy)
    write_report([summary.path], "report/")
"""
