"""Reports of runs: Table 1 with both drop-off columns, plots, the composition diagram."""
