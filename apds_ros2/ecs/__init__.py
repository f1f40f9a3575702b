"""The e-commerce service (ECS) simulator: world, clock, package rules, and the judge."""
