# Compute workers: virtual boards, two slots each. Each pod's name is its worker name, so a pod
# that is replaced comes back as a new worker and the old one's claims lapse with their lease.
# The password comes from the secret `hilrig-catalog` (key `password`), mounted as a file:
#   kubectl -n hilrig create secret generic hilrig-catalog --from-file=password=./catalog-password
apiVersion: apps/v1
kind: Deployment
metadata:
  name: hilrig-worker
  labels:
    app: hilrig-worker
spec:
  replicas: 4
  selector:
    matchLabels:
      app: hilrig-worker
  template:
    metadata:
      labels:
        app: hilrig-worker
    spec:
      terminationGracePeriodSeconds: 15
      securityContext:
        runAsNonRoot: true
        runAsUser: 999
        fsGroup: 999
      containers:
        - name: worker
          image: hilrig-worker:latest
          args: ["--board", "virtual", "--slots", "2", "--name", "$(POD_NAME)"]
          env:
            - name: POD_NAME
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
            - name: HILRIG_CATALOG
              value: postgres://hilrig@postgres.hilrig.svc:5432/hilrig?sslmode=require
            # The lab's CA for the database's certificate (else the image's trusted roots):
            # - name: HILRIG_CATALOG_CA_FILE
            #   value: /run/secrets/hilrig/ca.crt
            - name: HILRIG_CATALOG_PASSWORD_FILE
              value: /run/secrets/hilrig/password
          resources:
            requests:
              cpu: "2"
              memory: 256Mi
            limits:
              memory: 1Gi
          volumeMounts:
            - name: catalog-password
              mountPath: /run/secrets/hilrig
              readOnly: true
            - name: data
              mountPath: /var/lib/hilrig
            # The root file system is read-only; QEMU's control socket goes in a private
            # directory under /tmp.
            - name: tmp
              mountPath: /tmp
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
      volumes:
        - name: catalog-password
          secret:
            secretName: hilrig-catalog
            defaultMode: 0400
        - name: data
          emptyDir: {}
        - name: tmp
          emptyDir:
            medium: Memory
            sizeLimit: 64Mi
