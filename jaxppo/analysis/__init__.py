"""What is made of finished runs: policies, evaluation, statistics, plots, comparisons."""
