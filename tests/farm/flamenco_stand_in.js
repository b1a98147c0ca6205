// A stand-in for the job compiler of a Flamenco Manager (its goja VM), enough to run a job type
// script's compileJob(job) under node: the globals Flamenco documents for job types -- author.Task,
// author.Command, task.addCommand / addDependency, job.addTask, path (join, dirname, basename, stem),
// print, alert, frameChunker, frameCount, formatTimestampLocal -- with Flamenco's semantics.
//
// usage: node flamenco_stand_in.js SCRIPT.js '<job settings as JSON>'
// Prints {"jobType": ..., "tasks": [{name, type, dependencies, commands: [{name, parameters, totalStepCount}]}]}.
"use strict";
const fs = require("fs");
const vm = require("vm");
const nodePath = require("path");

function explodeFrames(text) {
    const frames = new Set();
    for (const part of String(text).split(",")) {
        const m = part.trim().match(/^(-?\d+)(?:(?:-|\.\.)(-?\d+))?$/);
        if (!m) throw `invalid frame range "${text}"`;
        const a = parseInt(m[1], 10), b = m[2] === undefined ? a : parseInt(m[2], 10);
        for (let f = a; f <= b; f++) frames.add(f);
    }
    return [...frames].sort((x, y) => x - y);
}

const tasks = [];
let nextId = 1;
const sandbox = {
    print: (...a) => console.error("print:", ...a),
    alert: (...a) => console.error("alert:", ...a),
    // Flamenco's frameChunker: chunks of at most chunkSize frames, in "A-B" / "A" / "A,B" notation.
    frameChunker: (frames, chunkSize) => {
        if (chunkSize < 1) throw "chunk size must be at least 1";
        const all = explodeFrames(frames), out = [];
        for (let i = 0; i < all.length; i += chunkSize) {
            const c = all.slice(i, i + chunkSize);
            out.push(c.length >= 3 && c[c.length - 1] - c[0] === c.length - 1 ? `${c[0]}-${c[c.length - 1]}` : c.join(","));
        }
        return out;
    },
    frameCount: (frames) => explodeFrames(frames).length,
    formatTimestampLocal: (t) => {
        const d = new Date(t), p = (n) => String(n).padStart(2, "0");
        return `${d.getFullYear()}-${p(d.getMonth() + 1)}-${p(d.getDate())}_${p(d.getHours())}${p(d.getMinutes())}${p(d.getSeconds())}`;
    },
    path: {
        join: (...a) => nodePath.posix.join(...a),
        dirname: (p) => nodePath.posix.dirname(p),
        basename: (p) => nodePath.posix.basename(p),
        stem: (p) => nodePath.posix.basename(p, nodePath.posix.extname(p)),
    },
    author: {
        Task: (name, type) => {
            if (!String(name).trim() || !String(type).trim()) throw "a task needs a name and a type";
            const task = { id: nextId++, name: String(name).trim(), type: String(type).trim(), commands: [], dependencies: [] };
            task.addCommand = (c) => { task.commands.push(c); };
            task.addDependency = (t) => { task.dependencies.push(t.id); };
            return task;
        },
        Command: (name, parameters, totalStepCount) => ({ name, parameters, totalStepCount: totalStepCount || 0 }),
    },
};
vm.createContext(sandbox);
vm.runInContext(fs.readFileSync(process.argv[2], "utf8"), sandbox, { filename: process.argv[2] });
const job = {
    name: "test job", jobType: "restir-gi-render", created: Date.UTC(2026, 0, 2, 3, 4, 5),
    settings: JSON.parse(process.argv[3]), metadata: {},
    addTask: (t) => { tasks.push(t); },
};
// The script's own globals (JOB_TYPE is a const: a lexical binding, read by evaluating its name).
const jobType = vm.runInContext("typeof JOB_TYPE === 'object' ? JOB_TYPE : null", sandbox);
const compileJob = vm.runInContext("typeof compileJob === 'function' ? compileJob : null", sandbox);
if (!jobType || !compileJob) {
    throw "the script does not define JOB_TYPE and compileJob(job)";
}
compileJob(job);
const strip = (t) => ({ id: t.id, name: t.name, type: t.type, dependencies: t.dependencies, commands: t.commands });
console.log(JSON.stringify({ jobType: jobType, settings: job.settings, tasks: tasks.map(strip) }));
