# Prometheus scrape config for MARLA runs (docs/metrics.md). marla-learner and `marla train`
# write <run_dir>/metrics.prom; node_exporter's textfile collector on each training node
# serves it with the node's own metrics:
#   prometheus-node-exporter --collector.textfile.directory=/var/lib/prometheus/node-exporter
# with a symlink per run in that directory (ln -s "$RUN_DIR/metrics.prom" .../marla-RUN.prom),
# or --collector.textfile.directory="$RUN_DIR" for a node that trains one run.
# Checked by tests/prometheus/prometheus_test.py (promtool check config).
global:
  scrape_interval: 15s      # metrics.prom changes every 2 s; 15 s is plenty for training curves
  evaluation_interval: 15s

scrape_configs:
  - job_name: node_exporter
    static_configs:
      # One target per training node (node_exporter's default port is 9100).
      - targets: ['learner-node:9100', 'worker-node-1:9100']
    # Prometheus keeps the exporter's instance label; every marla_* series also has run="...".
    metric_relabel_configs:
      # Keep only MARLA's series and the collector's own health metrics; drop the rest of the
      # node's metrics if another job already collects them.
      - source_labels: [__name__]
        regex: 'marla_.*|node_textfile_.*'
        action: keep
