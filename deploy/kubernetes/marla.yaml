# MARLA on Kubernetes: one learner (Deployment + Service) and N workers (Deployment), CURVE keys
# from Secrets. Make the keys with `marla keygen` and load them:
#   marla keygen learner && marla keygen worker
#   kubectl create secret generic marla-learner-key --from-file=learner.secret --from-file=learner.public
#   kubectl create secret generic marla-worker-key --from-file=worker.secret --from-file=learner.public
#   kubectl create secret generic marla-allow --from-file=worker.public
#   kubectl apply -f deploy/kubernetes/marla.yaml
# The run directory is a PersistentVolumeClaim, so a restarted learner resumes its run.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: marla-run
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests:
      storage: 1Gi
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: marla-learner
  labels: {app: marla, role: learner}
spec:
  replicas: 1
  strategy: {type: Recreate}
  selector:
    matchLabels: {app: marla, role: learner}
  template:
    metadata:
      labels: {app: marla, role: learner}
    spec:
      securityContext: {runAsNonRoot: true, fsGroup: 999}
      terminationGracePeriodSeconds: 60
      containers:
        - name: learner
          image: marla:latest
          command: ["/bin/sh", "-c"]
          args:
            - >-
              if [ -f /run-dir/metrics.csv ]; then set -- --resume /run-dir; else set -- --config /etc/marla/configs/m10-warm-last-action.textproto; fi;
              exec marla-learner "$@" --run-dir /run-dir --bind 'tcp://*:5555'
              --curve-secret /keys/learner.secret --allow /allow
          ports:
            - {containerPort: 5555, name: zmq}
          volumeMounts:
            - {name: run, mountPath: /run-dir}
            - {name: key, mountPath: /keys, readOnly: true}
            - {name: allow, mountPath: /allow, readOnly: true}
          resources:
            requests: {cpu: "2", memory: 2Gi}
      volumes:
        - name: run
          persistentVolumeClaim: {claimName: marla-run}
        - name: key
          secret: {secretName: marla-learner-key, defaultMode: 0440}  # group: the pod's fsGroup
        - name: allow
          secret: {secretName: marla-allow}
---
apiVersion: v1
kind: Service
metadata:
  name: marla-learner
spec:
  selector: {app: marla, role: learner}
  ports:
    - {port: 5555, targetPort: zmq, name: zmq}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: marla-worker
  labels: {app: marla, role: worker}
spec:
  replicas: 4
  selector:
    matchLabels: {app: marla, role: worker}
  template:
    metadata:
      labels: {app: marla, role: worker}
    spec:
      securityContext: {runAsNonRoot: true, fsGroup: 999}
      containers:
        - name: worker
          image: marla:latest
          command: ["marla-worker", "--learner", "tcp://marla-learner:5555",
                    "--curve-secret", "/keys/worker.secret", "--server-public", "/keys/learner.public"]
          volumeMounts:
            - {name: key, mountPath: /keys, readOnly: true}
          resources:
            requests: {cpu: "1", memory: 512Mi}
      volumes:
        - name: key
          secret: {secretName: marla-worker-key, defaultMode: 0440}
