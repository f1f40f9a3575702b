"""./apds grade: the spec's test cases run against a course program, in a sandbox."""
