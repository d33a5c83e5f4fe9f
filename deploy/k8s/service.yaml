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
  # No affinity: any pod answers for any session (it passes the request to
  # the pod that holds it, found in the session store), and plans need none.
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
