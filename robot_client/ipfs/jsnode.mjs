// mob's embedded IPFS node: js-ipfs (ipfs-core + ipfs-http-server) serving the Kubo RPC API on
// loopback. Started by robot_client/ipfs/node.py; prints one JSON line {"ready": ...} on stdout
// once the RPC answers, and stops cleanly on SIGTERM/SIGINT.
//
// Usage: node jsnode.mjs --modules DIR --repo DIR --api-port N --swarm-port N
// Loopback only: no bootstrap list, no MDNS, no WebRTC-star, no DHT, no delegates, no preload,
// no NAT port mapping, no relay.
import net from 'node:net'
import { syncBuiltinESMExports } from 'node:module'
import { join } from 'node:path'
import { pathToFileURL } from 'node:url'

// Disable Nagle on every libp2p TCP socket: bitswap's small want/have/block messages would
// otherwise wait for delayed ACKs (~0.3 s per fetch on loopback instead of a few ms).
const origConnect = net.Socket.prototype.connect
net.Socket.prototype.connect = function (...args) {
  this.setNoDelay(true)
  return origConnect.apply(this, args)
}
const origCreateServer = net.createServer
net.createServer = function (...args) {
  const server = origCreateServer.apply(this, args)
  server.on('connection', (socket) => socket.setNoDelay(true))
  return server
}
syncBuiltinESMExports()

function arg (name, fallback) {
  const i = process.argv.indexOf(`--${name}`)
  if (i === -1) {
    if (fallback === undefined) throw new Error(`missing --${name}`)
    return fallback
  }
  return process.argv[i + 1]
}

const modules = arg('modules')
const repo = arg('repo')
const apiPort = Number(arg('api-port'))
const swarmPort = Number(arg('swarm-port'))
const host = arg('host', '127.0.0.1')

const load = (pkg, file) => import(pathToFileURL(join(modules, pkg, file)).href)
const { create } = await load('ipfs-core', 'src/index.js')
const { HttpApi } = await load('ipfs-http-server', 'src/index.js')

const config = {
  Addresses: {
    Swarm: [`/ip4/${host}/tcp/${swarmPort}`],
    Announce: [],
    NoAnnounce: [],
    API: `/ip4/${host}/tcp/${apiPort}`,
    Gateway: '',
    RPC: '',
    Delegates: []
  },
  Bootstrap: [],
  Discovery: { MDNS: { Enabled: false }, webRTCStar: { Enabled: false } },
  Routing: { Type: 'none' },
  Pubsub: { Enabled: false },
  Swarm: { DisableNatPortMap: true, ConnMgr: { LowWater: 10, HighWater: 50 } }
}

const ipfs = await create({
  repo,
  config,
  preload: { enabled: false },
  relay: { enabled: false, hop: { enabled: false } },
  start: true,
  silent: true
})
// The repo keeps the config of its first start; re-apply ours on every start.
await ipfs.config.replace({ ...(await ipfs.config.getAll()), ...config })
const api = new HttpApi(ipfs)
await api.start()

const id = await ipfs.id()
process.stdout.write(JSON.stringify({
  ready: true,
  peer_id: id.id.toString(),
  addresses: id.addresses.map(String),
  api: `http://${host}:${apiPort}`,
  pid: process.pid
}) + '\n')

let stopping = false
async function stop () {
  if (stopping) return
  stopping = true
  try {
    await api.stop()
    await ipfs.stop()
  } finally {
    process.exit(0)
  }
}
process.on('SIGTERM', stop)
process.on('SIGINT', stop)
