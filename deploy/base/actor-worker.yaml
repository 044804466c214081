# The actor-workers: each steps distributed.envs_per_actor simulators with the current policy,
# streams transitions to the replay-server over gRPC and watches the learner for new policies.
# Stateless: replicas is the scaling knob (keep distributed.actors in train.toml equal to it).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: acrnav-actor
  labels:
    app.kubernetes.io/name: acrnav
    app.kubernetes.io/component: actor-worker
spec:
  replicas: 4
  selector:
    matchLabels:
      app.kubernetes.io/name: acrnav
      app.kubernetes.io/component: actor-worker
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxSurge: 25%
      maxUnavailable: 25%
  template:
    metadata:
      labels:
        app.kubernetes.io/name: acrnav
        app.kubernetes.io/component: actor-worker
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
        prometheus.io/path: /metrics
    spec:
      terminationGracePeriodSeconds: 30
      enableServiceLinks: false
      # acrnav never calls the Kubernetes API: no service-account token in the pod.
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: actor-worker
          image: acrnav
          imagePullPolicy: IfNotPresent
          command: ["actor-worker"]
          args:
            - --config=/etc/acrnav/train.toml
            - --actor-index=auto
            - --transport=grpc
            - --replay=http://acrnav-replay-0.acrnav-replay:50051
            - --learner=http://acrnav-learner:50052
            - --monitor-listen=0.0.0.0:50053
            - --metrics-listen=0.0.0.0:9090
            - --health-listen=0.0.0.0:8081
            - --token-file=/etc/acrnav/token/token
          env:
            - name: OMP_WAIT_POLICY
              value: PASSIVE
            - name: OMP_NUM_THREADS
              valueFrom:
                resourceFieldRef:
                  containerName: actor-worker
                  resource: requests.cpu
                  divisor: "1"
            - name: RUST_LOG
              value: info
          ports:
            - name: monitor
              containerPort: 50053
            - name: metrics
              containerPort: 9090
            - name: health
              containerPort: 8081
          resources:
            requests:
              cpu: "1"
              memory: 512Mi
            limits:
              cpu: "1"
              memory: 1Gi
          livenessProbe:
            grpc:
              port: 8081
            initialDelaySeconds: 5
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 6
          readinessProbe:
            grpc:
              port: 8081
              service: ""
            periodSeconds: 5
            timeoutSeconds: 3
          securityContext:
            runAsNonRoot: true
            runAsUser: 10001
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: config
              mountPath: /etc/acrnav/train.toml
              subPath: train.toml
              readOnly: true
            - name: token
              mountPath: /etc/acrnav/token
              readOnly: true
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: config
          configMap:
            name: acrnav-train
        - name: token
          secret:
            secretName: acrnav-token
            defaultMode: 0440
        - name: tmp
          emptyDir:
            sizeLimit: 256Mi
