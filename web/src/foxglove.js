// A foxglove.websocket.v1 client for one hydrotwin session. The connection lives in a
// dedicated worker (`stream-worker.js`: subscriptions, service calls, parameters, reconnects
// with backoff, and the operator's 40 ms heartbeat on /joystick/input); this is the page's
// side of it.

export class SessionStream {
  /**
   * @param {string} sessionId
   * @param {{onMessage?: (topic: string, value: any, timeS: number, receivedMs: number) => void,
   *          onState?: (state: {connected: boolean, retryInMs?: number, closeCode?: number, reason?: string}) => void,
   *          onStatus?: (level: number, message: string) => void,
   *          onParameters?: (values: {name: string, value: any}[]) => void}} handlers
   */
  constructor(sessionId, handlers) {
    this.handlers = handlers;
    this.services = new Set(); // the services the server advertised
    this.pending = new Map(); // call id -> {resolve, reject}
    this.nextCall = 1;
    this.connected = false;
    this.worker = new Worker(new URL('./stream-worker.js', import.meta.url), { type: 'module', name: `session ${sessionId}` });
    this.worker.onmessage = ({ data }) => this.receive(data);
    this.worker.onerror = (event) => console.error(`the session's stream worker failed: ${event.message}`);
    this.worker.postMessage({ op: 'open', sessionId });
  }

  receive(data) {
    switch (data.type) {
      case 'state':
        this.connected = data.state.connected;
        this.handlers.onState?.(data.state);
        break;
      case 'services':
        this.services = new Set(data.names);
        break;
      case 'message':
        // Received when the page has it, on the page's clock.
        this.handlers.onMessage?.(data.topic, data.value, data.timeS, performance.now());
        break;
      case 'status':
        this.handlers.onStatus?.(data.level, data.message);
        break;
      case 'parameters':
        this.handlers.onParameters?.(data.values);
        break;
      case 'answer':
      case 'failure': {
        const call = this.pending.get(data.callId);
        this.pending.delete(data.callId);
        if (data.type === 'answer') call?.resolve(data.value);
        else call?.reject(new Error(data.message));
        break;
      }
      default:
        break;
    }
  }

  close() {
    this.worker.postMessage({ op: 'close' });
    for (const { reject } of this.pending.values()) reject(new Error('the view closed'));
    this.pending.clear();
  }

  /** Calls a service (`/session/estop`, …); resolves with its JSON response. */
  call(name, request = {}) {
    if (!this.connected || !this.services.has(name)) return Promise.reject(new Error(`not connected (${name})`));
    const callId = this.nextCall++;
    return new Promise((resolve, reject) => {
      this.pending.set(callId, { resolve, reject });
      this.worker.postMessage({ op: 'call', callId, name, request });
    });
  }

  /**
   * The handle state the page has just read; the worker publishes the newest on
   * /joystick/input every 40 ms while `publish` (the lease is held), and the deadman
   * released once this has not been called for 100 ms.
   */
  setInput(input, publish) {
    this.worker.postMessage({ op: 'input', input, publish });
  }

  /** Publishes one handle state now (whether the server takes it is the server's call). */
  publishJoystick(input) {
    if (!this.connected) return false;
    this.worker.postMessage({ op: 'publishOnce', input });
    return true;
  }

  getParameters() {
    this.worker.postMessage({ op: 'getParameters' });
  }

  setParameters(parameters) {
    this.worker.postMessage({ op: 'setParameters', parameters });
  }
}
