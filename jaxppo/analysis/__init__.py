"""What is made of finished runs: policies, evaluation, statistics, plots, sweep reports."""
