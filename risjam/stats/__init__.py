"""Statistics and the report, from tidy tables only: the shared estimators (``statistics``: bootstrap CIs, P(better),
IQM, convergence, the collapse rule), the measured tables (``measures``: goal reach, optimality gap, seed spread),
the paper's claims and their verdicts (``claims``), the findings of the beyond-the-paper experiments (``findings``),
the REPORT's generated section (``report``), a user's runs beside the committed ones (``compare``) and Markdown
rendering (``markdown``)."""
