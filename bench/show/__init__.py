"""show: pictures and pages of a run: plots, the HTML report and its templates, inspection of EXR files."""
