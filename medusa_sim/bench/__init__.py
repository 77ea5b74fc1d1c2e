"""The benchmark of record (``medusa-sim benchmark``): a frozen, versioned task set of path
following, cooperative path following, moving path following and navigation on the MuJoCo hulls
(:mod:`medusa_sim.bench.suite`, ``v1.toml``), the figures and scores of a design against the
thesis's reference design (:mod:`medusa_sim.bench.score`), the run as one campaign
(:mod:`medusa_sim.bench.run`), the score card (:mod:`medusa_sim.bench.card`), and the baselines'
leaderboard (:mod:`medusa_sim.bench.leaderboard`)."""
