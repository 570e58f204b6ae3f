apiVersion: apps/v1
kind: Deployment
metadata:
  name: amp-serve
spec:
  replicas: 2
  selector:
    matchLabels:
      app: amp-serve
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 0
      maxSurge: 1
  template:
    metadata:
      labels:
        app: amp-serve
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
        prometheus.io/path: /metrics
    spec:
      terminationGracePeriodSeconds: 45
      securityContext:
        runAsNonRoot: true
        runAsUser: 65532
        runAsGroup: 65532
      containers:
        - name: amp-server
          image: amp-serve:latest
          imagePullPolicy: IfNotPresent
          envFrom:
            - configMapRef:
                name: amp-serve
          ports:
            - name: grpc
              containerPort: 50051
              protocol: TCP
            - name: http
              containerPort: 8080
              protocol: TCP
            # /metrics (no token): for the Prometheus scraper only; no Service exposes it.
            - name: admin
              containerPort: 9090
              protocol: TCP
          volumeMounts:
            - name: keys
              mountPath: /etc/amp/keys
              readOnly: true
          # Ready only once the model is loaded and a warm-up prediction ran; unready again
          # as soon as SIGTERM starts the drain, so new calls go elsewhere.
          readinessProbe:
            httpGet:
              path: /ready
              port: http
            periodSeconds: 2
            failureThreshold: 1
          livenessProbe:
            httpGet:
              path: /health
              port: http
            initialDelaySeconds: 10
            periodSeconds: 10
            failureThreshold: 3
          startupProbe:
            httpGet:
              path: /health
              port: http
            periodSeconds: 2
            failureThreshold: 60
          # Give the endpoints controller time to drop this pod before the drain begins.
          lifecycle:
            preStop:
              exec:
                command: ["sleep", "5"]
          # One inference thread plus burn's rayon pool: CPU is what batching trades for
          # throughput. Memory: the model (7 MB), the map cache and the active scenes.
          resources:
            requests:
              cpu: "2"
              memory: 1Gi
            limits:
              cpu: "4"
              memory: 2Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
      volumes:
        # Tenant names and SHA-256 digests of their tokens (deploy/README.md, "Security").
        - name: keys
          secret:
            secretName: amp-serve-keys
