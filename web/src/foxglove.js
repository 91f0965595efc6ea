// A foxglove.websocket.v1 client for one hydrotwin session: subscribes to every advertised
// channel, calls services, publishes /joystick/input, follows parameters, and reconnects
// with exponential backoff (0.5 s doubling to 8 s) when the connection drops.

const SUBPROTOCOL = 'foxglove.websocket.v1';
const JOYSTICK_TOPIC = '/joystick/input';
const BACKOFF_MIN_MS = 500;
const BACKOFF_MAX_MS = 8000;
const decoder = new TextDecoder();
const encoder = new TextEncoder();

export class SessionStream {
  /**
   * @param {string} sessionId
   * @param {{onMessage?: (topic: string, value: any, timeS: number, receivedMs: number) => void,
   *          onState?: (state: {connected: boolean, retryInMs?: number, closeCode?: number, reason?: string}) => void,
   *          onStatus?: (level: number, message: string) => void,
   *          onParameters?: (values: {name: string, value: any}[]) => void}} handlers
   */
  constructor(sessionId, handlers) {
    this.sessionId = sessionId;
    this.handlers = handlers;
    this.channels = new Map(); // subscription id -> topic
    this.services = new Map(); // name -> id
    this.pending = new Map(); // call id -> {resolve, reject}
    this.nextCall = 1;
    this.backoffMs = BACKOFF_MIN_MS;
    this.closed = false;
    this.connected = false;
    this.joystickChannel = null;
    this.connect();
  }

  connect() {
    const scheme = location.protocol === 'https:' ? 'wss' : 'ws';
    const url = `${scheme}://${location.host}/ws?session=${encodeURIComponent(this.sessionId)}`;
    const ws = new WebSocket(url, [SUBPROTOCOL]);
    ws.binaryType = 'arraybuffer';
    this.ws = ws;
    ws.onopen = () => {
      this.connected = true;
      this.backoffMs = BACKOFF_MIN_MS;
      this.handlers.onState?.({ connected: true });
    };
    ws.onmessage = (event) => this.receive(event.data);
    ws.onclose = (event) => {
      const wasConnected = this.connected;
      this.connected = false;
      this.joystickChannel = null;
      for (const { reject } of this.pending.values()) reject(new Error('the connection closed'));
      this.pending.clear();
      if (this.closed) return;
      // Every drop is retried (a restarted server ends its sessions with 1001 too); the
      // backoff keeps a server that refuses or is gone from being hammered.
      const retryInMs = this.backoffMs;
      this.handlers.onState?.({ connected: false, retryInMs, closeCode: event.code, reason: event.reason, wasConnected });
      setTimeout(() => { if (!this.closed) this.connect(); }, this.backoffMs);
      this.backoffMs = Math.min(this.backoffMs * 2, BACKOFF_MAX_MS);
    };
  }

  close() {
    this.closed = true;
    this.ws?.close(1000);
  }

  receive(data) {
    const receivedMs = performance.now();
    if (typeof data === 'string') {
      let message;
      try { message = JSON.parse(data); } catch { return; }
      switch (message.op) {
        case 'advertise': {
          const subscriptions = [];
          for (const channel of message.channels) {
            this.channels.set(channel.id, channel.topic);
            subscriptions.push({ id: channel.id, channelId: channel.id });
          }
          this.send({ op: 'subscribe', subscriptions });
          break;
        }
        case 'advertiseServices':
          for (const service of message.services) this.services.set(service.name, service.id);
          break;
        case 'serviceCallFailure': {
          const call = this.pending.get(message.callId);
          this.pending.delete(message.callId);
          call?.reject(new Error(message.message));
          break;
        }
        case 'status':
          this.handlers.onStatus?.(message.level, message.message);
          break;
        case 'parameterValues':
          this.handlers.onParameters?.(message.parameters);
          break;
        default:
          break;
      }
      return;
    }
    const view = new DataView(data);
    const opcode = view.getUint8(0);
    if (opcode === 1) {
      const topic = this.channels.get(view.getUint32(1, true));
      if (topic === undefined) return;
      let value;
      try { value = JSON.parse(decoder.decode(new Uint8Array(data, 13))); } catch { return; }
      // The message's timestamp is the session time, ns.
      const timeS = Number(view.getBigUint64(5, true)) / 1e9;
      this.handlers.onMessage?.(topic, value, timeS, receivedMs);
    } else if (opcode === 3) {
      const callId = view.getUint32(5, true);
      const encodingLength = view.getUint32(9, true);
      const call = this.pending.get(callId);
      this.pending.delete(callId);
      let value = null;
      try { value = JSON.parse(decoder.decode(new Uint8Array(data, 13 + encodingLength))); } catch { /* empty */ }
      call?.resolve(value);
    }
  }

  send(message) {
    if (this.ws?.readyState === WebSocket.OPEN) this.ws.send(JSON.stringify(message));
  }

  /** Calls a service (`/session/estop`, …); resolves with its JSON response. */
  call(name, request = {}) {
    const id = this.services.get(name);
    if (!this.connected || id === undefined) return Promise.reject(new Error(`not connected (${name})`));
    const callId = this.nextCall++;
    const body = encoder.encode(JSON.stringify(request));
    const encoding = encoder.encode('json');
    const frame = new Uint8Array(13 + encoding.length + body.length);
    const view = new DataView(frame.buffer);
    view.setUint8(0, 2);
    view.setUint32(1, id, true);
    view.setUint32(5, callId, true);
    view.setUint32(9, encoding.length, true);
    frame.set(encoding, 13);
    frame.set(body, 13 + encoding.length);
    return new Promise((resolve, reject) => {
      this.pending.set(callId, { resolve, reject });
      this.ws.send(frame);
      setTimeout(() => {
        if (this.pending.delete(callId)) reject(new Error(`${name}: no answer in 5 s`));
      }, 5000);
    });
  }

  /** Publishes the operator's handle on /joystick/input (advertised on first use). */
  publishJoystick(input) {
    if (!this.connected) return false;
    if (this.joystickChannel === null) {
      this.joystickChannel = 1;
      this.send({ op: 'advertise', channels: [{ id: 1, topic: JOYSTICK_TOPIC, encoding: 'json', schemaName: 'hydrotwin/JoystickInput' }] });
    }
    const body = encoder.encode(JSON.stringify(input));
    const frame = new Uint8Array(5 + body.length);
    new DataView(frame.buffer).setUint8(0, 1);
    new DataView(frame.buffer).setUint32(1, this.joystickChannel, true);
    frame.set(body, 5);
    this.ws.send(frame);
    return true;
  }

  getParameters() {
    this.send({ op: 'getParameters', parameterNames: [], id: 'all' });
    this.send({ op: 'subscribeParameterUpdates', parameterNames: [] });
  }

  setParameters(parameters) {
    this.send({ op: 'setParameters', parameters, id: 'set' });
  }
}
