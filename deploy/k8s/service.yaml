# The usual entry point: curl and grpcurl, and clients that are happy with the cluster's
# connection-level balancing (gRPC keeps one connection, so one client sticks to one pod).
apiVersion: v1
kind: Service
metadata:
  name: amp-serve
spec:
  type: ClusterIP
  selector:
    app: amp-serve
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      appProtocol: kubernetes.io/h2c
    - name: http
      port: 8080
      targetPort: http
