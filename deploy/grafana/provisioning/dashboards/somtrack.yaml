apiVersion: 1
providers:
  - name: somtrack
    folder: somtrack
    type: file
    allowUiUpdates: false
    options:
      path: /var/lib/grafana/dashboards
