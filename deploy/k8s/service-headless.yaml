# One DNS record per ready pod, for client-side balancing: the amp client (or any gRPC client
# with round-robin over DNS) spreads calls over every pod instead of pinning one connection.
apiVersion: v1
kind: Service
metadata:
  name: amp-serve-headless
spec:
  clusterIP: None
  selector:
    app: amp-serve
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
