# The paper's study flown by the four controllers on 30 seeds (120 lockstep flights, about 4 minutes on two
# cores): the same seeds for every controller, so `campaign report` pairs them.
#   asmc-gcs campaign run compare-controllers && asmc-gcs campaign report campaigns/compare-controllers
name: compare-controllers
scenarios: [paper-study]
controllers: [asmc, smc, fts, pid]
seeds: 30
draws: 1
keep_worst: 3
rank_metric: attitude.rmse
