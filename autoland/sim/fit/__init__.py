"""Identification of the simulated drone's flight-model constants from flight data.

`data` holds the time series the fits take (commands, motion capture, navdata), `readers` builds
them from files, `dynamics` and `sensors` fit them (pure functions over arrays), `identify` runs
every fit the data allow and `report` turns the result into a `sim:` overlay, Markdown, JSON and
plots. docs/simulator.md, "Fitting the model to flight data", states the model and the method.
"""
