"""A stand-in for a run's folder as `sweep show` / `sweep compare` read it (sweep.report.summary.open_run):
the manifest, the metrics table, no damaged chunk, no kept rows."""


class FakeStore:
    def __init__(self, df, manifest):
        self.manifest, self.df = manifest, df

    def load_metrics(self):
        return self.df

    def damaged_chunks(self):
        return {}

    def kept_line(self):
        return ""
