"""hanoi-bench: the paper's evaluation protocol and tables for any installed agent.

``hanoi-bench run --agent NAME --setting all`` plays 50 fixed episodes per setting and
streams one JSON line per episode; ``hanoi-bench report`` turns results files into the
paper's Table II (and Table I from energy-meter files); ``hanoi-bench plans`` grades text
plans (Tables III and IV) and ``hanoi-bench plan-queries`` renders the image pairs VLM
planners are asked about. See ``hanoi-bench --help``.

Modules, one job each:

- :mod:`~hanoi_env.benchmark.agents`: the agent protocol, entry-point discovery
  (``hanoi_env.agents``), the ``scripted`` (privileged) and ``random`` agents;
- :mod:`~hanoi_env.benchmark.settings`: ``move``/``hanoi3``/``hanoi4``/``hanoi5`` and
  their fixed, seeded episode lists;
- :mod:`~hanoi_env.benchmark.protocols`: the evaluation protocols (``--protocol``:
  ``paper``, the default, the paper's runner; ``strict``);
- :mod:`~hanoi_env.benchmark.runner`: the episode loop (the harness keeps the detector);
- :mod:`~hanoi_env.benchmark.results`: the JSONL results format (schema there), resume;
- :mod:`~hanoi_env.benchmark.parallel`: this process, ``--workers`` processes, ``--ray``;
- :mod:`~hanoi_env.benchmark.session`: one run, from options to a results file;
- :mod:`~hanoi_env.benchmark.energy`: energy-meter, optional;
- :mod:`~hanoi_env.benchmark.video`: MP4 of both cameras with the current command;
- :mod:`~hanoi_env.benchmark.stats`, :mod:`~hanoi_env.benchmark.tables`,
  :mod:`~hanoi_env.benchmark.report`, :mod:`~hanoi_env.benchmark.plots`: reports;
- :mod:`~hanoi_env.benchmark.plans`: the plan classifier (Tables III and IV);
- :mod:`~hanoi_env.benchmark.queries`: query sets for VLM planners (image pairs + manifest);
- :mod:`~hanoi_env.benchmark.paper`: the paper's figures, for comparison columns;
- :mod:`~hanoi_env.benchmark.workflows`: ``demo`` and ``reproduce``;
- :mod:`~hanoi_env.benchmark.cli`: the ``hanoi-bench`` command.

Python use::

    from hanoi_env.benchmark.energy import open_energy
    from hanoi_env.benchmark.session import RunOptions, run_benchmark
    from hanoi_env.benchmark.report import write_report

    with open_energy() as energy:
        energy.measure_idle(10)
        summary = run_benchmark(RunOptions(agent="nsm", setting="hanoi3", episodes=50, protocol="paper"), energy)
    write_report([summary.path], "report/")
"""
