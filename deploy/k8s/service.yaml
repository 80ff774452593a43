# In-cluster address of the API: http://excavator-dyn/ (port 80 → the pods' 8080).
apiVersion: v1
kind: Service
metadata:
  name: excavator-dyn
  labels:
    app.kubernetes.io/name: excavator-dyn
    app.kubernetes.io/component: api
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: excavator-dyn
    app.kubernetes.io/component: api
  ports:
    - name: http
      port: 80
      targetPort: http
      protocol: TCP
