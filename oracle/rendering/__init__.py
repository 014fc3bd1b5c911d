"""Mitsuba 3 and pyrender: variant switch, scenes, reference rendering, lines, live oracle, noisy stacks."""
