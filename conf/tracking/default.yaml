# MLflow: the local SQLite store under paths.root unless MLFLOW_TRACKING_URI is set.
enabled: true          # false: no MLflow runs
experiment: idc        # MLflow experiment name
uri: null              # tracking URI (null: MLFLOW_TRACKING_URI, else sqlite:///<paths.root>/mlflow.db)
