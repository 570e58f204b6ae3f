# After amp-rollouts completes: its 16 shards joined into /out/submission.binproto, the file the
# Sim Agents Challenge takes (`amp-model merge` refuses a scenario rolled out twice).
apiVersion: batch/v1
kind: Job
metadata:
  name: amp-rollouts-merge
  labels:
    app.kubernetes.io/name: amp-rollouts
spec:
  backoffLimit: 2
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
        - name: merge
          image: amp-serve:latest
          command:
            - sh
            - -c
            - exec amp-model merge --inputs /out/shard-*.binproto --out /out/submission.binproto
          resources:
            requests:
              cpu: 500m
              memory: 1Gi
          volumeMounts:
            - name: out
              mountPath: /out
      volumes:
        - name: out
          persistentVolumeClaim:
            claimName: amp-rollouts
