# kubectl apply -k deploy/k8s     (after creating the Secrets: deploy/README.md)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: flapfarm
resources:
  - namespace.yaml
  - configmap.yaml
  - coordinator.yaml
  - worker.yaml
# Point at your registry: kustomize edit set image flapfarm=registry.example.org/flapfarm:0.1.0
images:
  - name: flapfarm
    newTag: latest
