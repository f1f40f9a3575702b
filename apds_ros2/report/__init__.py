"""Reports of runs, rendered from data: Table 1 with both drop-off columns, plots, the
composition diagram, report.md; every computation they show is done in apds_ros2/analysis/."""
