# Compute workers of the fleet: `kubectl apply -k deploy/k8s` after editing the catalog URL in
# worker.yaml and creating the secret (docs/fleet.md).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: hilrig
resources:
  - namespace.yaml
  - worker.yaml
