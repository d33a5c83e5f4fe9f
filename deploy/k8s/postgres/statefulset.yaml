apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: himap-postgres
  labels:
    app.kubernetes.io/name: himap-postgres
    app.kubernetes.io/component: session-store
spec:
  serviceName: himap-postgres
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: himap-postgres
  template:
    metadata:
      labels:
        app.kubernetes.io/name: himap-postgres
    spec:
      securityContext:
        runAsNonRoot: true
        # The image's postgres user.
        runAsUser: 999
        fsGroup: 999
      containers:
        - name: postgres
          image: postgres:16
          ports:
            - name: postgres
              containerPort: 5432
          env:
            - name: POSTGRES_USER
              value: himap
            - name: POSTGRES_DB
              value: himap
            - name: POSTGRES_PASSWORD
              valueFrom:
                secretKeyRef:
                  name: himap-postgres
                  key: password
            - name: PGDATA
              value: /var/lib/postgresql/data/pgdata
          volumeMounts:
            - name: data
              mountPath: /var/lib/postgresql/data
          readinessProbe:
            exec:
              command: ["pg_isready", "-U", "himap", "-d", "himap"]
            periodSeconds: 5
          # A 10 000-robot session writes about 120 KiB a step; the store
          # keeps at most snapshot_steps (300) steps of entries and one state
          # per session (BENCHMARKS.md), so a few GiB hold many sessions.
          resources:
            requests:
              cpu: 500m
              memory: 512Mi
            limits:
              memory: 1Gi
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 10Gi
