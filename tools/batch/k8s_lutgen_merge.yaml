# Merge Job for the shards of k8s_lutgen_job.yaml: writes /data/merged.lut and prints its info.
apiVersion: batch/v1
kind: Job
metadata:
  name: rodyman-lutgen-merge
spec:
  backoffLimit: 1
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: rodyman:latest
          command: ["/bin/sh", "-c"]
          args:
            - >-
              rodyman lutgen merge /data/merged.lut /data/shard*.lut &&
              rodyman lutgen info /data/merged.lut --json
          volumeMounts:
            - name: lut
              mountPath: /data
      volumes:
        - name: lut
          persistentVolumeClaim:
            claimName: rodyman-lut
