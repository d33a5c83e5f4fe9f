# A single-node PostgreSQL for trying himap's replicas, and the `himap-store`
# Secret the himap Deployment reads its URL from:
#   kubectl apply -k deploy/k8s/postgres && kubectl apply -k deploy/k8s
# Not for production: one pod, one volume, a password written here. With a
# managed or operated PostgreSQL, skip this and create the Secret yourself:
#   kubectl create secret generic himap-store \
#     --from-literal=url='postgres://himap:PASSWORD@HOST:5432/himap'
# himap creates its tables on start (migrations/postgres/).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - statefulset.yaml
  - service.yaml
generatorOptions:
  disableNameSuffixHash: true
secretGenerator:
  - name: himap-postgres
    literals:
      - password=himap-trial-change-me
  - name: himap-store
    literals:
      - url=postgres://himap:himap-trial-change-me@himap-postgres:5432/himap
