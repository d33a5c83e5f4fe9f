apiVersion: v1
kind: Service
metadata:
  name: himap
  labels:
    app.kubernetes.io/name: himap
  annotations:
    prometheus.io/scrape: "true"
    prometheus.io/port: "9090"
    prometheus.io/path: /metrics
spec:
  type: ClusterIP
  # A session lives in the pod that created it (its store is that pod's, until
  # the PostgreSQL store lets every replica answer every session): a
  # controller's requests stay on one pod. Plans need no affinity.
  sessionAffinity: ClientIP
  sessionAffinityConfig:
    clientIP:
      timeoutSeconds: 28800
  selector:
    app.kubernetes.io/name: himap
  ports:
    - name: http
      port: 80
      targetPort: http
      protocol: TCP
    - name: ops
      port: 9090
      targetPort: ops
      protocol: TCP
    # gRPC (himap.v1.Planner); `grpc` in the name tells meshes the protocol.
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
