"""The report: ablation table, error plots and overlays in one HTML folder
(docs/report.md). ``report.make_report`` is the entry point; ``inputs`` reads results,
predictions and the evaluation manifest; ``error_breakdown`` computes the per-joint
errors and their breakdowns; ``plots`` and ``overlays`` draw them, ``page`` and
``index`` write the page. It may import evaluation/, submission/, geometry/, data/ and
the top-level modules."""
