"""Human-facing output: terminal tables, figures, the HTML report and a run's results document.

Figures are drawn in worker processes beside a run's other work (:class:`FigureWorkers`);
:mod:`~aimmcal.report.outputs` writes a run's results document, CSVs, figures and report.
"""

from aimmcal._face import lazy_face

__all__, __getattr__, __dir__ = lazy_face(
    __name__,
    {
        "console": "tables",
        "error_table": "tables",
        "parameter_table": "tables",
        "plot_errors_per_pose": "plots",
        "save_figure": "plots",
        "plot_error_histogram": "figures",
        "plot_workshop_layout": "figures",
        "plot_predicted_curve": "figures",
        "plot_uncertainty_map": "maps",
        "plot_checks": "monitor",
        "plot_tracking": "monitor",
        "plot_study": "study_plots",
        "plot_layouts": "study_plots",
        "render_html_report": "html",
        "write_html_report": "html",
        "FigureWorkers": "background",
        "results_document": "outputs",
        "write_outputs": "outputs",
        "write_report": "outputs",
        "write_measured_report": "outputs",
    },
)
