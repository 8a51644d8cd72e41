# MLflow: the local SQLite store under paths.root unless MLFLOW_TRACKING_URI is set.
enabled: true
experiment: idc
uri: null
