apiVersion: v1
kind: Service
metadata:
  name: himap-postgres
  labels:
    app.kubernetes.io/name: himap-postgres
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: himap-postgres
  ports:
    - name: postgres
      port: 5432
      targetPort: postgres
