apiVersion: apps/v1
kind: Deployment
metadata:
  name: himap
  labels:
    app.kubernetes.io/name: himap
    app.kubernetes.io/component: planner-service
spec:
  replicas: 2
  revisionHistoryLimit: 5
  selector:
    matchLabels:
      app.kubernetes.io/name: himap
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 0
      maxSurge: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: himap
      annotations:
        # Scraped by a Prometheus that honours these annotations (see also
        # service.yaml); /metrics is on the ops port.
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
        prometheus.io/path: /metrics
    spec:
      # drain_seconds (20) plus room for the last events and the exit.
      terminationGracePeriodSeconds: 35
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: himap
          image: ghcr.io/example/himap:0.1.0
          imagePullPolicy: IfNotPresent
          args: ["serve", "--config", "/etc/himap/himap.toml"]
          ports:
            - name: http
              containerPort: 8080
              protocol: TCP
            - name: ops
              containerPort: 9090
              protocol: TCP
            - name: grpc
              containerPort: 50051
              protocol: TCP
          env:
            - name: HIMAP_SERVER__LISTEN
              value: "0.0.0.0:8080"
            - name: HIMAP_SERVER__OPS_LISTEN
              value: "0.0.0.0:9090"
            - name: HIMAP_SERVER__GRPC_LISTEN
              value: "0.0.0.0:50051"
            - name: HIMAP_LOG__FORMAT
              value: json
            # Extra models (fine-tuned ones) beside the image's default: every
            # *.safetensors on the himap-models volume (models-pvc.yaml).
            - name: HIMAP_MODELS__DIR
              value: /models
            # Sessions in PostgreSQL, shared by the replicas: each session is
            # held by one pod under a lease; a pod that dies has its sessions
            # taken over by another within sessions.lease_seconds (6), one
            # stopped by a rolling update hands them over at once, and any
            # pod answers for any session (no affinity needed). The URL
            # (postgres://user:password@host:5432/db) comes from a Secret:
            # an external database's, or the trial StatefulSet's
            # (deploy/k8s/postgres/). Without it the pod does not start.
            - name: HIMAP_SESSIONS__STORE
              valueFrom:
                secretKeyRef:
                  name: himap-store
                  key: url
                  optional: false
            # Where the other replicas reach this pod's session routes (HTTP
            # and gRPC).
            - name: POD_IP
              valueFrom:
                fieldRef:
                  fieldPath: status.podIP
            - name: HIMAP_SESSIONS__ADVERTISE
              value: "http://$(POD_IP):8080"
            - name: HIMAP_SESSIONS__ADVERTISE_GRPC
              value: "http://$(POD_IP):50051"
            # Required: without the Secret the pod does not start (and were
            # the variable empty, himap refuses to serve on 0.0.0.0 without
            # a token; server.auth = "none" is the explicit way out).
            - name: HIMAP_SERVER__AUTH_TOKEN
              valueFrom:
                secretKeyRef:
                  name: himap-auth
                  key: token
                  optional: false
          volumeMounts:
            - name: config
              mountPath: /etc/himap
              readOnly: true
            - name: models
              mountPath: /models
              readOnly: true
          # Model loading happens before the listeners open.
          startupProbe:
            httpGet:
              path: /healthz
              port: ops
            periodSeconds: 2
            failureThreshold: 60
          livenessProbe:
            httpGet:
              path: /healthz
              port: ops
            periodSeconds: 10
            timeoutSeconds: 2
            failureThreshold: 3
          # gRPC health (grpc.health.v1) serves while /readyz is ready, so the
          # one probe covers both: it fails during the drain, and when the gRPC
          # listener is not answering.
          readinessProbe:
            grpc:
              port: 50051
            periodSeconds: 5
            timeoutSeconds: 2
            failureThreshold: 2
          lifecycle:
            # Let endpoint removal reach the load balancers before SIGTERM; after it the
            # server fails /readyz and answers new plans 503 until its plans have drained.
            preStop:
              exec:
                command: ["sleep", "5"]
          # The limit is what the configured plans and sessions may hold
          # (configmap.yaml, each bounded at admission), with the model:
          #   sessions: max_live 2 x max_session_memory_mb 2048   4096 MiB
          #   plans: max_live_plans 4 x max_plan_memory_mb 512   2048 MiB
          #   finished plans kept: plans.max_retained_mb           256 MiB
          #   the default model and libtorch (measured 120-210)    256 MiB
          #   total                                               6656 MiB
          # (a search's own state, search_memory_mb, is within its plan's).
          # Each extra model has its own inference threads and weights:
          # raise the limit (and CPU) with their number.
          resources:
            requests:
              cpu: "2"
              memory: 2Gi
            limits:
              memory: 6656Mi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
      volumes:
        - name: config
          configMap:
            name: himap-config
        - name: models
          persistentVolumeClaim:
            claimName: himap-models
            readOnly: true
