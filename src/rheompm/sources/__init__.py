"""Material sources: emitters (printer nozzles) and the G-code toolpaths that drive them."""
