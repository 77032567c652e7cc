"""``ttc-assist bench``: timing figures, each measured next to a reference in the same run.

The machine this runs on may be a shared VM whose absolute timings drift, so every figure is
reported with a reference measured at the same time on the same machine, and as a ratio.
Benchmarks are not tests: nothing here asserts a time.  Sections (one module each):

* :mod:`daemon.bench.system`    -- device loop at 1 kHz, end to end scan -> force, peak RSS
  (the three real processes over Zenoh, a reference loop and cyclictest beside them);
* :mod:`daemon.bench.assist`    -- one assist step, readable numpy TTC against the compiled
  (numba) one (goal: within 1.5x), and the N x M scaling curve;
* :mod:`daemon.bench.transport` -- one-way latency and CPU of the bus against raw Zenoh and UDP
  (paced latency and CPU per message: goal 1.2x raw Zenoh; back-to-back latency is queueing,
  reported without a goal);
* virtual time                   -- :func:`daemon.bench.virtual.compare_kernels` (readable vs
  compiled: goals 20x and 50x real time per CPU second) and
  :func:`daemon.bench.virtual.compare_parts` (each compiled part against its readable twin).
"""
