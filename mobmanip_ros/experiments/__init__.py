"""The paper's §5 experiments on the offline loop: scenarios, metrics, parallel runs, figures, tables, bags."""
