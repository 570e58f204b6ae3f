# Closed-loop rollouts of a whole WOMD split for the Sim Agents Challenge, sharded over an
# Indexed Job: pod I of N rolls out every scenario whose position over the sorted TFRecord
# shards is I modulo N (`amp-model rollouts --shard I/N`), writing /out/shard-I.binproto.
# Then `kubectl apply -f deploy/k8s/rollouts/merge-job.yaml` joins them into one submission.
# Not part of the server's kustomization: apply it on its own,
#   kubectl apply -f deploy/k8s/rollouts/job.yaml
# with the split on the `womd` claim (read-only) and room for the shards on `amp-rollouts`.
# N is `completions` and the `--shard` denominator below; keep them equal. For GPU pods, build
# the image with `--features cuda`, add `--device cuda` and request `nvidia.com/gpu: 1`.
apiVersion: batch/v1
kind: Job
metadata:
  name: amp-rollouts
  labels:
    app.kubernetes.io/name: amp-rollouts
spec:
  completionMode: Indexed
  completions: 16
  parallelism: 16
  backoffLimit: 32
  template:
    metadata:
      labels:
        app.kubernetes.io/name: amp-rollouts
    spec:
      restartPolicy: Never
      securityContext:
        runAsNonRoot: true
        runAsUser: 65532
        fsGroup: 65532
      containers:
        - name: rollouts
          image: amp-serve:latest
          command:
            - sh
            - -c
            - >-
              exec amp-model rollouts --model /opt/amp/small.ampw
              --scenarios $(ls /data/validation/*.tfrecord* | sort)
              --rollouts 32 --seed 0 --shard ${JOB_COMPLETION_INDEX}/16
              --out /out/shard-${JOB_COMPLETION_INDEX}.binproto
          resources:
            requests:
              cpu: "2"
              memory: 2Gi
            limits:
              memory: 4Gi
          volumeMounts:
            - name: womd
              mountPath: /data
              readOnly: true
            - name: out
              mountPath: /out
      volumes:
        - name: womd
          persistentVolumeClaim:
            claimName: womd
            readOnly: true
        - name: out
          persistentVolumeClaim:
            claimName: amp-rollouts
