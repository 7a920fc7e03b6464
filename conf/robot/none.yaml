# No robot trajectory after the run (the default of experiments.run).
name: none
enabled: false
