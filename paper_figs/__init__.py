"""The paper's §V figures and tables, rebuilt from lscbench results directories (harness §6).

``python -m paper_figs --profile quick`` reads the results of the comparisons in ``paper_figs.data.PLAN`` and
writes PNG + PDF figures and Markdown + CSV tables to ``paper_figs/out/<profile>/``; ``--run`` first runs (or
resumes) those comparisons through ``lscbench.compare``.
"""
