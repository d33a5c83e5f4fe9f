# The extra models every replica serves beside the image's default model
# (HIMAP_MODELS__DIR=/models in deployment.yaml): copy fine-tuned
# `*.safetensors` files onto this volume, then restart the Deployment
# (kubectl rollout restart deployment/himap); models are read at start-up.
# Model files are binary and over a ConfigMap's 1 MiB, hence a volume. The pods
# mount it read-only; ReadWriteMany lets all replicas mount it on any node and
# an operator's pod write to it, so it needs a storage class that offers
# ReadWriteMany (NFS, CephFS, a cloud file store). An empty volume serves the
# default model alone.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: himap-models
  labels:
    app.kubernetes.io/name: himap
spec:
  accessModes:
    - ReadWriteMany
  resources:
    requests:
      storage: 1Gi
