"""The chapters the report runs, in order, and the parameters it sets in every one."""

NOTEBOOKS = ("01_data_cleaning", "02_normalisation", "03_baselines", "04_rlstm", "05_error_analysis", "06_beyond",
             "07_surveillance", "08_alerts")
# chapters that do not depend on the dataset: run with this one only
ONCE = {"07_surveillance": "uav-sim", "08_alerts": "uav-sim"}
# what the report sets for every notebook (each takes those it declares)
RUN_PARAMETERS = ("dataset", "profile", "reports_root", "data_root", "progress")


def notebooks_for(dataset: str, notebooks=NOTEBOOKS) -> tuple:
    """The chapters a dataset's run executes (a dataset-independent chapter runs once)."""
    return tuple(n for n in notebooks if ONCE.get(n, dataset) == dataset)
