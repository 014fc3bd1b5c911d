"""Mitsuba 3 and pyrender: the variant switch, scene descriptions, reference rendering, visible lines,
the live oracle and noisy-stack rendering."""
