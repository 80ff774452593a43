# kubectl apply -k deploy/k8s   (add -n NAMESPACE, or an overlay with `namespace:`)
#
# The service (ConfigMap of limits, Deployment, Service, HPA, PDB) and one run of the
# oil-temperature sweep (its ConfigMap and the Indexed Job). The Job runs once; see
# sweep-job.yaml to rerun it.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - configmap.yaml
  - deployment.yaml
  - service.yaml
  - hpa.yaml
  - pdb.yaml
  - sweep-configmap.yaml
  - sweep-job.yaml
# Point the image at your registry here (or with `kustomize edit set image`).
images:
  - name: excavator-dyn
    newTag: 0.1.0
