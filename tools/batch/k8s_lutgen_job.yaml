# Kubernetes Indexed Job: one LUT shard per completion index (`rodyman lutgen --shards N
# --shard $JOB_COMPLETION_INDEX`), then a merge Job.
#
#   kubectl apply -f tools/batch/k8s_lutgen_job.yaml        # PVC + shard Job
#   kubectl wait --for=condition=complete job/rodyman-lutgen --timeout=48h
#   kubectl apply -f tools/batch/k8s_lutgen_merge.yaml      # merge Job
#
# `completions` must equal SHARDS. The image must contain the `rodyman` binary and the scenario
# files (built from this repository, e.g. `cargo build --release -p tools` copied onto
# debian:stable-slim with the runtime libraries of OpenCV). Checkpoints live on the shared volume,
# so a pod that is evicted and restarted resumes its shard.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: rodyman-lut
spec:
  accessModes: ["ReadWriteMany"]
  resources:
    requests:
      storage: 1Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: rodyman-lutgen
spec:
  completionMode: Indexed
  completions: 64
  parallelism: 16
  backoffLimitPerIndex: 3
  maxFailedIndexes: 8
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: lutgen
          image: rodyman:latest
          env:
            - name: SHARDS
              value: "64"
            - name: RAYON_NUM_THREADS
              value: "2"
          command: ["/bin/sh", "-c"]
          args:
            - >-
              exec rodyman lutgen
              --scenario /opt/rodyman/tools/scenarios/chapter.toml
              --shards "$SHARDS" --shard "$JOB_COMPLETION_INDEX"
              --states 10
              --out /data/shard$JOB_COMPLETION_INDEX.lut
              --checkpoint /data/shard$JOB_COMPLETION_INDEX.ckpt
          resources:
            requests:
              cpu: "2"
              memory: 1Gi
            limits:
              cpu: "2"
              memory: 2Gi
          volumeMounts:
            - name: lut
              mountPath: /data
      volumes:
        - name: lut
          persistentVolumeClaim:
            claimName: rodyman-lut
