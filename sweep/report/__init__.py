"""The report layer: what a person reads of a run: the HTML page (its data, opening view and
JavaScript view), the compare page, the show / ls / compare text, a model's description, CSV export."""
