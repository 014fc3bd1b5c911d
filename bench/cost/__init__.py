"""cost: what a renderer would do instead, at equal cost and equal time: equal-cost tables and timing."""
